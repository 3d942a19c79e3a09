"""Self-calibration of the camera mount from a drive along the rows: height, pitch, roll and yaw.

The idea. On flat ground the crop rows are parallel lines a known distance ``S`` apart. Back-projected through
the *right* mount, every frame's plant points fall on such lines; through a wrong one they fan out (wrong pitch
or roll), crowd together or spread (wrong height) or bend the spacing from left to right (wrong roll). So the
mount is the solution of a robust nonlinear least squares over frames (:func:`scipy.optimize.least_squares`,
``loss="soft_l1"``):

* global unknowns: the pitch, the roll and ``H_p``, the height of the camera above the plane the plant points lie
  on; per frame: the row direction ``a_f`` (the tractor's heading plus the camera's yaw) and the rows' lateral
  phase ``c_f`` (the tractor's offset);
* residual of a plant point: its distance across the rows from the nearest line ``c_f + k·S`` (``k`` assigned
  from the current fit, re-assigned a few times), converted to *image pixels* (``× f / range``) so that far
  points, where a pixel covers decimetres, do not dominate;
* initialisation from the vanishing point of the rows (:class:`~cropline.rows.image_rows.ImageRowDetector`):
  its image row gives the pitch (``v_vp = c_y − f_y tan(pitch)``), its column the row direction, and the image
  spacing ``d(v)`` of the rows at the bottom of the image against ``S`` gives the height.

What is and is not observable, and how it is handled:

* **Height.** The rows fix ``H_p``, the camera's height above the plant points' plane (the classical detector's
  ``"mask"`` anchor, the leaves' whorl). The camera height is ``H = H_p + z_p`` with ``z_p`` =
  :data:`~cropline.rows.points.POINT_HEIGHT_FRACTION` × the plants' height, itself measured from the detection
  boxes through the fitted mount (:func:`~cropline.rows.points.estimate_plant_height_mm`); two fixed-point
  rounds. A plant-height error of 20 mm moves ``H`` by 7 mm.
* **Pitch and roll** are observable from one frame with three or more rows in view: the vanishing point gives
  the row direction, the perspective change of the spacing across the image gives the tilt about it (roll).
* **Yaw** relative to the rows is exactly confounded with the tractor's heading in any one frame (both turn the
  ground picture about the vertical). The estimate is ``yaw = −mean_f(a_f)``: it assumes that **the tractor
  follows the rows on average over the drive** (mean heading 0). A drive that crabs, or a short stretch of a
  weaving one, biases yaw by its mean heading; the reported uncertainty covers the frames' scatter, not that
  bias. Use a long, straight stretch.
* **Lateral position** of the camera on the tractor is not observable from the rows at all (it is the offset
  itself); ``lateral_mm`` and ``forward_mm`` are kept from the given camera file, or 0.

Robustness: weeds and gaps are points more than ``outlier_frac·S`` from every row (left out of each round);
frames with too few points, without a periodic row pattern (headland, bare soil) or whose residual scale is far
above the others' are rejected (and listed). Uncertainty per parameter: a delete-one-block jackknife over
contiguous blocks of frames (consecutive frames see the same plants, so frames are not independent samples),
never below the Jacobian's ``s²(JᵀJ)⁻¹``.

:class:`MountCheck` runs the same estimator at a low rate during ``cropline offset`` and warns when the mount
has drifted beyond the calibration's uncertainty.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares

from cropline.calib.verdict import LEVELS, Verdict
from cropline.errors import InputError
from cropline.geometry.camera import PIXEL_CENTRE_OFFSET, CameraModel
from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.geometry.mount import CameraMount
from cropline.offset.run import RunObserver, RunSummary
from cropline.rows.points import POINT_HEIGHT_FRACTION, estimate_plant_height_mm, mask_points_uv

#: Parameters estimated, in the order of :attr:`MountEstimate.std`.
PARAMS = ("height_mm", "pitch_deg", "roll_deg", "yaw_deg")


# ---------------------------------------------------------------------------------------------------- observations

@dataclass(frozen=True)
class FrameObservation:
    """One frame's plant points (``"mask"`` anchors of the classical detector) and its image-space rows.

    Attributes:
        index: frame number in the video.
        uv_px: shape ``(N, 2)``, plant points (project pixel convention, corner origin).
        weight: shape ``(N,)``, detection confidences.
        boxes_xyxy_px: shape ``(N, 4)``, the detections' boxes (for the plant height).
        vanishing_uv_px: ``(u, v)`` of the image rows' vanishing point, or NaN.
        bottom_spacing_px: image spacing of the rows at the image bottom ``d(v_bottom)``, or NaN.
        bottom_center_u_px: ``c(v_bottom)``, or NaN.
        row_confidence: the image-row detector's confidence (0 when it found none).
    """

    index: int
    uv_px: np.ndarray
    weight: np.ndarray
    boxes_xyxy_px: np.ndarray
    vanishing_uv_px: tuple[float, float] = (math.nan, math.nan)
    bottom_spacing_px: float = math.nan
    bottom_center_u_px: float = math.nan
    row_confidence: float = 0.0


def observe_frame(image_bgr: np.ndarray, index: int, detector=None, row_detector=None, *,
                  anchor: str = "mask") -> FrameObservation:
    """Detect plants and image rows in one frame (classical detector by default).

    ``anchor``: the plant point, as :mod:`cropline.rows.points` (``"mask"``: the thickest part of the vegetation in
    the box; ``"bottom"``: the box's bottom centre).
    """
    from cropline.detect.classical import ClassicalDetector

    detector = detector or ClassicalDetector()
    analyse = getattr(detector, "analyse", None)
    if analyse is not None:
        comp = analyse(image_bgr)
        dets, mask = comp.detections, comp.mask
        if not len(dets):
            uv = np.zeros((0, 2))
        elif anchor == "mask":
            uv = mask_points_uv(mask, dets.xyxy_px)
        elif anchor == "center":
            uv = dets.centers_uv_px
        elif anchor == "top":
            uv = np.column_stack((dets.centers_uv_px[:, 0], dets.xyxy_px[:, 1]))
        else:
            uv = dets.bottom_centers_uv_px
    else:
        dets, mask = detector(image_bgr), None
        uv = dets.bottom_centers_uv_px if len(dets) else np.zeros((0, 2))
    h = image_bgr.shape[0]
    vp, d_b, c_b, conf = (math.nan, math.nan), math.nan, math.nan, 0.0
    if row_detector is not None:
        rows = row_detector(mask) if mask is not None else row_detector.from_points(
            dets.centers_uv_px, (image_bgr.shape[1], h), weights=dets.confidence)
        if rows is not None:
            vp = (float(rows.vanishing_point_uv_px[0]), float(rows.vanishing_point_uv_px[1]))
            d_b, c_b, conf = float(rows.spacing_px[h - 1]), float(rows.center_u_px[h - 1]), float(rows.confidence)
    return FrameObservation(int(index), np.asarray(uv, float).reshape(-1, 2), dets.confidence.copy(),
                            dets.xyxy_px.copy(), vp, d_b, c_b, conf)


def read_video_frames(path: str | Path, *, every: int = 1, start: int = 0, max_frames: int | None = None
                      ) -> Iterator[tuple[int, np.ndarray]]:
    """``(index, image)`` of every ``every``-th frame of a video from ``start``, at most ``max_frames``."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError("cannot open the video", path=path)
    try:
        index, n = 0, 0
        while max_frames is None or n < max_frames:
            ok = cap.grab()
            if not ok:
                break
            if index >= start and (index - start) % every == 0:
                ok, image = cap.retrieve()
                if ok and image is not None:
                    yield index, image
                    n += 1
            index += 1
    finally:
        cap.release()


def video_frame_count(path: str | Path) -> int:
    cap = cv2.VideoCapture(str(path))
    try:
        return int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
    finally:
        cap.release()


def observe_video(path: str | Path, *, every: int = 3, start: int = 0, max_frames: int | None = 60,
                  detector=None, progress: bool = False, anchor: str = "mask") -> list[FrameObservation]:
    """:func:`observe_frame` over every ``every``-th frame of a video (a tqdm bar with ``progress``)."""
    from tqdm import tqdm

    from cropline.rows.image_rows import ImageRowDetector

    total = video_frame_count(path)
    expected = max(0, (total - start + every - 1) // every) if total else None
    if max_frames is not None and expected is not None:
        expected = min(expected, max_frames)
    rows = ImageRowDetector()
    out = []
    for index, image in tqdm(read_video_frames(path, every=every, start=start, max_frames=max_frames),
                             total=expected, desc="self-calibration frames", unit="frame", disable=not progress):
        out.append(observe_frame(image, index, detector, rows, anchor=anchor))
    return out


# ----------------------------------------------------------------------------------------------------- the model

def _rotation(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """Tractor-from-camera rotation for yaw 0 (as :class:`CameraMount`)."""
    return CameraMount(1000.0, pitch_deg, roll_deg, 0.0).rotation_tractor_from_camera


def _ground(rays_cam: np.ndarray, pitch_deg: float, roll_deg: float, height_mm: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays ``(N, 3)`` (camera frame, ``z = 1``) → ground ``X, Y`` (yaw 0, camera foot at the origin), range."""
    r = _rotation(pitch_deg, roll_deg)
    x, y, z = rays_cam[:, 0], rays_cam[:, 1], rays_cam[:, 2]
    t = [r[i, 0] * x + r[i, 1] * y + r[i, 2] * z for i in range(3)]
    down = np.where(t[2] < -1e-9, -t[2], np.nan)
    s = height_mm / down
    gx, gy = s * t[0], s * t[1]
    rng = s * np.sqrt(t[0] ** 2 + t[1] ** 2 + t[2] ** 2)
    return gx, gy, rng


def _coherence(q: np.ndarray, w: np.ndarray, spacing: float) -> complex:
    return complex(np.sum(w * np.exp(2j * np.pi * q / spacing)) / max(float(np.sum(w)), 1e-12))


@dataclass(frozen=True)
class SelfCalConfig:
    """Tuning of the row-based estimator (units in the names).

    Attributes:
        max_range_factor: use plant points up to this many camera heights ahead (far points: little information).
        min_points: a frame needs this many plant points on the rows.
        min_coherence: a frame's points must line up on a comb of the row spacing at least this well (0 … 1;
            headland, bare soil and weed patches fall below).
        outlier_frac: a point farther than this fraction of the spacing from every row is a weed (left out).
        loss, f_scale_px: robust loss of :func:`scipy.optimize.least_squares` and its scale (image pixels).
        reassign_rounds: row-assignment / fit rounds.
        reject_factor: frames whose robust residual scale exceeds this × the median frame's are rejected.
        jackknife_blocks: contiguous blocks of frames for the uncertainty (0: Jacobian only).
        height_rounds: fixed-point rounds of the plant height → point plane → camera height.
        roll_starts: roll values (deg) the fit is started from (the vanishing point does not give roll); the
            start whose plants end closest to the rows wins. Empty: roll 0 only.
        point_height_mm: height of the plant points' plane; ``None``: measured from the boxes.
        systematic_angle_deg, systematic_height_frac: added in quadrature to the statistical uncertainty of
            pitch and roll, and of the height: how far the plant points' effective height varies with range (which
            tilts the fitted plane) was measured over random mounts in ``benchmarks/selfcal_accuracy.py``
            (median pitch error 0.1° where the jackknife said 0.04°).
    """

    max_range_factor: float = 6.0
    min_points: int = 8
    min_coherence: float = 0.35
    outlier_frac: float = 0.3
    loss: str = "soft_l1"
    f_scale_px: float = 1.5
    reassign_rounds: int = 3
    reject_factor: float = 2.5
    jackknife_blocks: int = 8
    height_rounds: int = 2
    point_height_mm: float | None = None
    systematic_angle_deg: float = 0.1
    systematic_height_frac: float = 0.005
    roll_starts: tuple[float, ...] = (-4.0, 0.0, 4.0)


@dataclass(frozen=True)
class MountEstimate:
    """A mount estimated from a drive, with one standard deviation per parameter.

    Attributes:
        mount: the estimate (``lateral_mm``/``forward_mm`` as given: not observable from rows).
        std: ``{height_mm, pitch_deg, roll_deg, yaw_deg}`` → one standard deviation.
        method: ``"rows"``, ``"colmap"`` or ``"combined"``.
        frames_used, frames_rejected: frame indices; ``rejected_reasons`` says why each was left out.
        rms_px: robust residual scale of the plant points about the fitted rows, image pixels.
        point_plane_mm: height of the plant points' plane (``z_p``); ``plant_height_mm`` the measured plants.
        row_angles_deg: per used frame, the fitted row direction (heading + yaw), degrees.
        notes: what the estimate assumes (yaw from the mean heading, lateral kept).
        extra: method-specific numbers (e.g. the focal length pycolmap refined).
    """

    mount: CameraMount
    std: dict[str, float]
    method: str = "rows"
    frames_used: tuple[int, ...] = ()
    frames_rejected: tuple[int, ...] = ()
    rejected_reasons: dict[int, str] = field(default_factory=dict)
    rms_px: float = math.nan
    point_plane_mm: float = 0.0
    plant_height_mm: float | None = None
    row_angles_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    notes: tuple[str, ...] = ()
    extra: dict = field(default_factory=dict)

    def values(self) -> dict[str, float]:
        return {p: float(getattr(self.mount, p)) for p in PARAMS}

    def line(self) -> str:
        """``height 2003.1 ± 12.0 mm, pitch 30.02 ± 0.08°, …`` for the terminal and the file's notes."""
        v, s = self.values(), self.std
        return (f"height {v['height_mm']:.1f} ± {s['height_mm']:.1f} mm, pitch {v['pitch_deg']:.3f} ± "
                f"{s['pitch_deg']:.3f}°, roll {v['roll_deg']:.3f} ± {s['roll_deg']:.3f}°, yaw {v['yaw_deg']:.3f} ± "
                f"{s['yaw_deg']:.3f}°")


class _Problem:
    """The stacked least-squares problem over frames (see the module docstring), vectorised over all points.

    Parameters ``x = (pitch_deg, roll_deg, H_p, a_0, c_0, a_1, c_1, …)``; residuals in image pixels, weighted by
    the square root of the detection confidence.
    """

    def __init__(self, rays: list[np.ndarray], weights: list[np.ndarray], spacing_mm: float, fx: float) -> None:
        self.rays, self.weights, self.spacing, self.fx = rays, weights, spacing_mm, fx
        self.n = len(rays)
        self.all_rays = np.concatenate(rays) if rays else np.zeros((0, 3))
        self.all_w = np.sqrt(np.concatenate(weights)) if weights else np.zeros(0)
        self.fid = np.concatenate([np.full(len(r), f) for f, r in enumerate(rays)]) if rays else np.zeros(0, int)
        self.k = np.zeros(len(self.all_rays))
        self.use = np.ones(len(self.all_rays), bool)

    def frame_q(self, f: int, pitch: float, roll: float, hp: float, angle_rad: float
                ) -> tuple[np.ndarray, np.ndarray]:
        gx, gy, rng = _ground(self.rays[f], pitch, roll, hp)
        return gx * math.cos(angle_rad) + gy * math.sin(angle_rad), rng

    def _parts(self, x: np.ndarray, glob: tuple[float, float, float] | None = None):
        pitch, roll, hp = glob if glob is not None else (x[0], x[1], x[2])
        sel = self.use
        gx, gy, rng = _ground(self.all_rays[sel], pitch, roll, hp)
        fid = self.fid[sel]
        a, c = x[3::2][fid], x[4::2][fid]
        ca, sa = np.cos(a), np.sin(a)
        g = self.fx / rng * self.all_w[sel]
        q = gx * ca + gy * sa
        return q, c, g, gx, gy, ca, sa, fid

    def residuals(self, x: np.ndarray) -> np.ndarray:
        q, c, g, *_ = self._parts(x)
        r = (q - c - self.k[self.use] * self.spacing) * g
        return np.where(np.isfinite(r), r, 1e3)

    def jacobian(self, x: np.ndarray):
        from scipy.sparse import csr_matrix

        q, c, g, gx, gy, ca, sa, fid = self._parts(x)
        base = (q - c - self.k[self.use] * self.spacing) * g
        m = len(q)
        cols = [np.zeros(m)] * 3
        for i, step in enumerate((1e-4, 1e-4, 1e-2)):
            glob = [x[0], x[1], x[2]]
            glob[i] += step
            q2, _, g2, *_ = self._parts(x, tuple(glob))
            cols[i] = ((q2 - c - self.k[self.use] * self.spacing) * g2 - base) / step
        da = (-gx * sa + gy * ca) * g
        dc = -g
        rows = np.arange(m)
        data = np.concatenate([cols[0], cols[1], cols[2], da, dc])
        ri = np.concatenate([rows, rows, rows, rows, rows])
        ci = np.concatenate([np.zeros(m, int), np.ones(m, int), np.full(m, 2), 3 + 2 * fid, 4 + 2 * fid])
        data = np.where(np.isfinite(data), data, 0.0)
        return csr_matrix((data, (ri, ci)), shape=(m, 3 + 2 * self.n))

    def assign(self, x: np.ndarray, outlier_frac: float, max_range_mm: float) -> None:
        self.use = np.ones(len(self.all_rays), bool)
        gx, gy, rng = _ground(self.all_rays, x[0], x[1], x[2])
        a, c = x[3::2][self.fid], x[4::2][self.fid]
        q = gx * np.cos(a) + gy * np.sin(a)
        k = np.round((q - c) / self.spacing)
        resid = q - c - k * self.spacing
        self.k = np.where(np.isfinite(k), k, 0.0)
        self.use = np.isfinite(resid) & (np.abs(resid) <= outlier_frac * self.spacing) & (rng <= max_range_mm)
        # every frame keeps at least one point, so that its parameters stay determined
        for f in np.setdiff1d(np.arange(self.n), self.fid[self.use]):
            self.use[np.flatnonzero(self.fid == f)[:1]] = True

    def used_per_frame(self) -> np.ndarray:
        return np.bincount(self.fid[self.use], minlength=self.n)

    def frame_scale(self, x: np.ndarray) -> np.ndarray:
        """Robust residual scale (px) of each frame's used points."""
        r = np.abs(self.residuals(x)) / np.maximum(self.all_w[self.use], 1e-3)
        fid = self.fid[self.use]
        out = np.full(self.n, np.inf)
        for f in range(self.n):
            rf = r[fid == f]
            if len(rf):
                out[f] = 1.4826 * float(np.median(rf))
        return out


def _frame_init(problem: _Problem, f: int, pitch: float, roll: float, hp: float, angle0: float,
                max_range_mm: float) -> tuple[float, float, float]:
    """Best row direction and phase of one frame on a comb of the spacing: ``(angle_rad, phase_mm, coherence)``."""
    best = (angle0, 0.0, -1.0)
    for step_deg, half in ((0.5, 8.0), (0.05, 0.6)):
        centre = best[0] if best[2] >= 0 else angle0
        for a in centre + np.radians(np.arange(-half, half + 1e-9, step_deg)):
            q, rng = problem.frame_q(f, pitch, roll, hp, a)
            ok = np.isfinite(q) & (rng <= max_range_mm)
            if ok.sum() < 3:
                continue
            w = problem.weights[f][ok] * (problem.fx / rng[ok])  # like the pixel residual's weight
            z = _coherence(q[ok], w, problem.spacing)
            if abs(z) > best[2]:
                best = (float(a), float(np.angle(z) / (2 * np.pi) * problem.spacing), abs(z))
    return best


def _solve(problem: _Problem, x0: np.ndarray, cfg: SelfCalConfig, max_range_mm: float) -> tuple[np.ndarray, object]:
    x = x0.copy()
    result = None
    for _ in range(cfg.reassign_rounds):
        problem.assign(x, cfg.outlier_frac, max_range_mm)
        lower = np.full_like(x, -np.inf)
        upper = np.full_like(x, np.inf)
        lower[:3], upper[:3] = (0.5, -45.0, 50.0), (89.5, 45.0, 50_000.0)
        x = np.clip(x, lower + 1e-9, upper - 1e-9)
        scale = np.ones_like(x)
        scale[:3] = (0.1, 0.1, 10.0)
        scale[3::2], scale[4::2] = 1e-3, 5.0
        result = least_squares(problem.residuals, x, jac=problem.jacobian, loss=cfg.loss,
                               f_scale=cfg.f_scale_px, x_scale=scale, bounds=(lower, upper), method="trf",
                               tr_solver="lsmr", max_nfev=40, xtol=1e-8, ftol=1e-8)
        x = result.x
    problem.assign(x, cfg.outlier_frac, max_range_mm)
    return x, result


def _jacobian_std(result, n_global: int = 3) -> np.ndarray:
    """``s² (JᵀJ)⁻¹`` standard deviations of the global parameters (robust-weighted Jacobian and residuals)."""
    j = result.jac.toarray() if hasattr(result.jac, "toarray") else np.asarray(result.jac)
    dof = max(len(result.fun) - j.shape[1], 1)
    s2 = 2.0 * float(result.cost) / dof
    try:
        cov = np.linalg.pinv(j.T @ j)
    except np.linalg.LinAlgError:
        return np.full(n_global, np.inf)
    return np.sqrt(np.clip(np.diag(cov)[:n_global] * s2, 0, None))


def _initial_guess(intr: CameraIntrinsics, obs: Sequence[FrameObservation], spacing_mm: float
                   ) -> tuple[float, float, float]:
    """``(pitch_deg, row_angle_rad, height_mm)`` from the median vanishing point and bottom spacing."""
    vps = np.array([o.vanishing_uv_px for o in obs if np.all(np.isfinite(o.vanishing_uv_px))
                    and o.row_confidence > 0.05])
    h = intr.height_px
    if len(vps) == 0:
        return 30.0, 0.0, math.nan
    vp = np.median(vps, axis=0)
    # a pinhole estimate (the VP is usually outside the image, where distortion models extrapolate badly)
    xn = (vp[0] - PIXEL_CENTRE_OFFSET - intr.cx) / intr.fx
    yn = (vp[1] - PIXEL_CENTRE_OFFSET - intr.cy) / intr.fy
    pitch = math.degrees(math.atan(-yn))
    pitch = float(np.clip(pitch, 2.0, 88.0))
    angle = math.atan(-xn * math.cos(math.radians(pitch)))
    d = np.array([(o.bottom_spacing_px, o.bottom_center_u_px) for o in obs
                  if np.isfinite(o.bottom_spacing_px) and np.isfinite(o.bottom_center_u_px) and o.row_confidence > 0.05])
    height = math.nan
    if len(d):
        ds, cb = np.median(d, axis=0)
        model = CameraModel(intr, CameraMount(1000.0, pitch))
        g = model.pixel_to_ground(np.array([[cb, h - 0.5], [cb + ds, h - 0.5]]))
        across = abs(float((g[1, 0] - g[0, 0]) * math.cos(angle) + (g[1, 1] - g[0, 1]) * math.sin(angle)))
        if np.isfinite(across) and across > 0:
            height = 1000.0 * spacing_mm / across
    return pitch, angle, height


def _height_scan(problem: _Problem, pitch: float, roll: float, angle: float, max_range_factor: float) -> float:
    """Fallback height: the smallest height whose points line up on the comb (larger multiples do too)."""
    heights = np.exp(np.linspace(np.log(300.0), np.log(15_000.0), 120))
    score = np.zeros(len(heights))
    for i, hp in enumerate(heights):
        vals = []
        for f in range(problem.n):
            vals.append(_frame_init(problem, f, pitch, roll, hp, angle, max_range_factor * hp)[2])
        score[i] = float(np.median(vals)) if vals else 0.0
    good = np.flatnonzero(score >= 0.8 * score.max())
    return float(heights[good[0]])


def estimate_mount_from_rows(intrinsics: CameraIntrinsics, row_spacing_mm: float,
                             observations: Sequence[FrameObservation], *, config: SelfCalConfig = SelfCalConfig(),
                             lateral_mm: float = 0.0, forward_mm: float = 0.0,
                             initial: CameraMount | None = None) -> MountEstimate:
    """Fit the mount to the rows of a stretch of frames (see the module docstring).

    ``initial``: start from this mount instead of the vanishing point (the online check does). Raises
    :class:`~cropline.errors.InputError` when too few frames show rows.
    """
    cfg = config
    if row_spacing_mm <= 0:
        raise InputError(f"row spacing must be positive, got {row_spacing_mm}", field="--row-spacing-mm")
    obs = [o for o in observations]
    reasons: dict[int, str] = {}
    keep = []
    for o in obs:
        if len(o.uv_px) < cfg.min_points:
            reasons[o.index] = f"{len(o.uv_px)} plant points (< {cfg.min_points})"
        else:
            keep.append(o)
    if len(keep) < 3:
        raise InputError(f"only {len(keep)} of {len(obs)} frames show enough plants for a mount estimate",
                         hint="use a stretch of the drive inside the field, with the crop in view")
    xy = [intrinsics.undistort_to_normalized(o.uv_px - PIXEL_CENTRE_OFFSET) for o in keep]
    rays = [np.column_stack((p, np.ones(len(p)))) for p in xy]
    weights = [np.clip(o.weight, 0.05, 1.0) for o in keep]
    problem = _Problem(rays, weights, float(row_spacing_mm), intrinsics.fx)

    if initial is not None:
        pitch0, roll0, angle0 = initial.pitch_deg, initial.roll_deg, -math.radians(initial.yaw_deg)
        height0 = initial.height_mm
    else:
        pitch0, angle0, height0 = _initial_guess(intrinsics, keep, row_spacing_mm)
        roll0 = 0.0
        if not math.isfinite(height0):
            height0 = _height_scan(problem, pitch0, roll0, angle0, cfg.max_range_factor)
    z_p = cfg.point_height_mm if cfg.point_height_mm is not None else 40.0
    hp0 = max(height0 - z_p, 100.0)

    # per-frame row direction and phase on the comb; frames without rows out
    x_frames, coh = [], []
    for f in range(problem.n):
        a, c, z = _frame_init(problem, f, pitch0, roll0, hp0, angle0, cfg.max_range_factor * hp0)
        x_frames.append((a, c))
        coh.append(z)
    coh = np.asarray(coh)
    good = [f for f in range(problem.n) if coh[f] >= cfg.min_coherence]
    for f in range(problem.n):
        if coh[f] < cfg.min_coherence:
            reasons[keep[f].index] = f"no row pattern (comb coherence {coh[f]:.2f} < {cfg.min_coherence})"
    if len(good) < 3:
        raise InputError(f"only {len(good)} frames show a periodic row pattern at {row_spacing_mm:g} mm",
                         hint="check --row-spacing-mm and that the video shows the crop rows")

    def subproblem(frames: list[int]) -> _Problem:
        return _Problem([rays[f] for f in frames], [weights[f] for f in frames], float(row_spacing_mm),
                        intrinsics.fx)

    def pack(frames: list[int], glob: tuple[float, float, float], per: dict[int, tuple[float, float]]) -> np.ndarray:
        return np.concatenate([np.asarray(glob, float)] + [np.asarray(per[f], float) for f in frames])

    per = {f: x_frames[f] for f in range(problem.n)}
    glob = (pitch0, roll0, hp0)
    frames = good
    max_range = cfg.max_range_factor * hp0
    if initial is None and cfg.roll_starts:
        # the vanishing point says nothing about roll: a few starts, the one whose plants sit closest to rows wins
        quick = replace(cfg, reassign_rounds=2)
        best = None
        for roll_start in cfg.roll_starts:
            sub = subproblem(frames)
            per_s = {}
            for i, f in enumerate(frames):
                a, c, _z = _frame_init(sub, i, pitch0, roll_start, hp0, per[f][0], max_range)
                per_s[f] = (a, c)
            x, _ = _solve(sub, pack(frames, (pitch0, roll_start, hp0), per_s), quick, max_range)
            score = float(np.median(sub.frame_scale(x)))
            if best is None or score < best[0]:
                best = (score, (float(x[0]), float(x[1]), float(x[2])),
                        {f: (float(x[3 + 2 * i]), float(x[4 + 2 * i])) for i, f in enumerate(frames)})
        glob, per = best[1], {**per, **best[2]}
    for _round in range(3):  # fit, reject frames by residual, refit (and once more)
        sub = subproblem(frames)
        x, result = _solve(sub, pack(frames, glob, per), cfg, max_range)
        glob = (float(x[0]), float(x[1]), float(x[2]))
        for i, f in enumerate(frames):
            per[f] = (float(x[3 + 2 * i]), float(x[4 + 2 * i]))
        max_range = cfg.max_range_factor * glob[2]
        scale = sub.frame_scale(x)
        n_used = sub.used_per_frame()
        ref = float(np.median(scale[np.isfinite(scale)])) if np.isfinite(scale).any() else np.inf
        bad = [(f, s, n) for f, s, n in zip(frames, scale, n_used, strict=True)
               if not (s <= cfg.reject_factor * ref) or n < cfg.min_points]
        if not bad or len(frames) - len(bad) < 3 or _round == 2:
            break
        for f, s, n in bad:
            reasons[keep[f].index] = (f"residual {s:.2f} px > {cfg.reject_factor:g} × median {ref:.2f} px"
                                      if n >= cfg.min_points else f"{n} points on the rows (< {cfg.min_points})")
        frames = [f for f in frames if f not in {b[0] for b in bad}]

    # the plants' height → the points' plane → the camera height (fixed point)
    plant_h = None
    if cfg.point_height_mm is None:
        for _ in range(cfg.height_rounds):
            mount = CameraMount(glob[2] + z_p, glob[0], glob[1], 0.0)
            model = CameraModel(intrinsics, mount)
            hs = []
            from cropline.detect.base import Detections

            for f in frames:
                o = keep[f]
                dets = Detections(o.boxes_xyxy_px, o.weight, np.zeros(len(o.weight), np.int64))
                hp_f = estimate_plant_height_mm(dets, model)
                if hp_f is not None:
                    hs.append(hp_f)
            if not hs:
                break
            plant_h = float(np.median(hs))
            z_p = POINT_HEIGHT_FRACTION["mask"] * plant_h
    hp = glob[2]
    angles = np.array([per[f][0] for f in frames])
    yaw = -math.degrees(float(np.mean(angles)))
    mount = CameraMount(hp + z_p, glob[0], glob[1], yaw, lateral_mm, forward_mm)

    # uncertainty: the Jacobian, and a delete-one-block jackknife over contiguous blocks of frames
    sub = subproblem(frames)
    x_final = pack(frames, glob, per)
    sub.assign(x_final, cfg.outlier_frac, max_range)
    r = sub.residuals(x_final)
    scale = sub.frame_scale(x_final)
    rms = float(np.median(scale[np.isfinite(scale)])) if np.isfinite(scale).any() else math.nan
    std_j = _jacobian_std(result) if result is not None else np.full(3, np.inf)
    std = {"pitch_deg": float(std_j[0]), "roll_deg": float(std_j[1]), "height_mm": float(std_j[2])}
    yaw_std = math.degrees(float(np.std(angles, ddof=1) / math.sqrt(len(angles)))) if len(angles) > 1 else math.inf
    std["yaw_deg"] = yaw_std
    blocks = min(cfg.jackknife_blocks, len(frames) // 2)
    if blocks >= 3:
        parts = np.array_split(np.arange(len(frames)), blocks)
        reps = []
        for part in parts:
            left = [f for i, f in enumerate(frames) if i not in set(part.tolist())]
            sub_b = subproblem(left)
            cfg_b = replace(cfg, reassign_rounds=1)
            xb, _ = _solve(sub_b, pack(left, glob, per), cfg_b, max_range)
            ang_b = xb[3::2]
            reps.append((xb[2], xb[0], xb[1], -math.degrees(float(np.mean(ang_b)))))
        reps = np.asarray(reps)
        jk = np.sqrt((blocks - 1) / blocks * np.sum((reps - reps.mean(axis=0)) ** 2, axis=0))
        for name, value in zip(("height_mm", "pitch_deg", "roll_deg", "yaw_deg"), jk, strict=True):
            std[name] = max(std[name], float(value))
    # the points' plane: a 25 % error of the plant-height model (fraction × measured height)
    std["height_mm"] = float(math.hypot(std["height_mm"], 0.25 * z_p, cfg.systematic_height_frac * (hp + z_p)))
    for p in ("pitch_deg", "roll_deg"):
        std[p] = float(math.hypot(std[p], cfg.systematic_angle_deg))
    del r
    notes = (
        "yaw is relative to the rows, from the mean row direction over the drive: it assumes the tractor followed "
        "the rows on average (mean heading 0)",
        "lateral_mm and forward_mm are not observable from the rows: kept as given",
        f"camera height = height above the plant points' plane {hp:.1f} mm + that plane {z_p:.1f} mm"
        + (f" ({POINT_HEIGHT_FRACTION['mask']:.2f} × measured plant height {plant_h:.0f} mm)" if plant_h else
           " (assumed)"),
    )
    used_idx = tuple(keep[f].index for f in frames)
    rejected = tuple(sorted(set(o.index for o in obs) - set(used_idx)))
    for i in rejected:
        reasons.setdefault(i, "rejected")
    return MountEstimate(mount, std, "rows", used_idx, rejected, {i: reasons[i] for i in rejected}, rms, z_p,
                         plant_h, np.degrees(angles), notes, {"frame_rms_px": scale.tolist()})


def estimate_mount_from_video(video: str | Path, intrinsics: CameraIntrinsics, row_spacing_mm: float, *,
                              every: int = 3, start: int = 0, max_frames: int | None = 60, detector=None,
                              config: SelfCalConfig = SelfCalConfig(), lateral_mm: float = 0.0,
                              forward_mm: float = 0.0, progress: bool = False) -> MountEstimate:
    """:func:`observe_video` then :func:`estimate_mount_from_rows` (intrinsics scaled to the video's size)."""
    obs = observe_video(video, every=every, start=start, max_frames=max_frames, detector=detector,
                        progress=progress)
    if not obs:
        raise InputError("no frame could be read", path=video)
    intr = _match_size(intrinsics, video)
    return estimate_mount_from_rows(intr, row_spacing_mm, obs, config=config, lateral_mm=lateral_mm,
                                    forward_mm=forward_mm)


def _match_size(intrinsics: CameraIntrinsics, video: str | Path) -> CameraIntrinsics:
    cap = cv2.VideoCapture(str(video))
    try:
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    finally:
        cap.release()
    if (w, h) == intrinsics.size or w <= 0:
        return intrinsics
    if abs(w / h - intrinsics.width_px / intrinsics.height_px) < 0.01:
        return intrinsics.scaled(w, h)
    raise InputError(f"the intrinsics are for {intrinsics.width_px}x{intrinsics.height_px} but the video is {w}x{h}",
                     path=video)


# ------------------------------------------------------------------------------------ combination and verdict

def combine_estimates(a: MountEstimate, b: MountEstimate) -> MountEstimate:
    """Inverse-variance mean of two estimates, parameter by parameter; ``extra["disagreement_sigma"]`` holds
    ``|a − b| / √(σa² + σb²)`` per parameter (above ~3: one of them is wrong, see :func:`judge_mount`)."""
    va, vb = a.values(), b.values()
    values, std, disagree = {}, {}, {}
    for p in PARAMS:
        sa, sb = a.std.get(p, math.inf), b.std.get(p, math.inf)
        wa = 1 / sa**2 if math.isfinite(sa) and sa > 0 else 0.0
        wb = 1 / sb**2 if math.isfinite(sb) and sb > 0 else 0.0
        if wa + wb == 0:
            values[p], std[p] = va[p], sa
        else:
            values[p] = (wa * va[p] + wb * vb[p]) / (wa + wb)
            std[p] = math.sqrt(1 / (wa + wb))
        both = math.hypot(sa, sb)
        disagree[p] = abs(va[p] - vb[p]) / both if math.isfinite(both) and both > 0 else math.nan
    mount = replace(a.mount, **values)
    notes = a.notes + tuple(n for n in b.notes if n not in a.notes)
    return MountEstimate(mount, std, "combined", a.frames_used, a.frames_rejected, a.rejected_reasons, a.rms_px,
                         a.point_plane_mm, a.plant_height_mm, a.row_angles_deg, notes,
                         {"disagreement_sigma": disagree, "parts": {a.method: va, b.method: vb},
                          "parts_std": {a.method: a.std, b.method: b.std}})


@dataclass(frozen=True)
class MountThresholds:
    """Verdict thresholds for a self-calibrated mount (one standard deviation)."""

    angle_good_deg: float = 0.3
    angle_redo_deg: float = 1.0
    height_good_frac: float = 0.015
    height_redo_frac: float = 0.05
    frames_good: int = 15
    frames_redo: int = 5
    rms_good_px: float = 3.0  # the plants' own spread about the row line is most of it (a V4 leaf: ± 150 mm)
    rms_redo_px: float = 6.0
    disagreement_redo_sigma: float = 4.0
    disagreement_good_sigma: float = 2.5


def judge_mount(est: MountEstimate, thresholds: MountThresholds = MountThresholds()) -> Verdict:
    """``good`` / ``acceptable`` (check it) / ``redo``, in the vocabulary of :mod:`cropline.calib.verdict`."""
    t = thresholds
    levels, findings, advice = [], [], []
    for p in ("pitch_deg", "roll_deg"):
        s = est.std[p]
        level = 0 if s <= t.angle_good_deg else (1 if s <= t.angle_redo_deg else 2)
        levels.append(level)
        findings.append(f"{p.split('_')[0]} ± {s:.2f}° (good ≤ {t.angle_good_deg:g})")
        if level and "longer" not in " ".join(advice):
            advice.append("Use a longer stretch with at least three rows in view and the crop clearly visible.")
    rel = est.std["height_mm"] / est.mount.height_mm
    level = 0 if rel <= t.height_good_frac else (1 if rel <= t.height_redo_frac else 2)
    levels.append(level)
    findings.append(f"height ± {rel:.1%} (good ≤ {t.height_good_frac:.1%})")
    if level:
        advice.append("Check --row-spacing-mm; the height scales with it.")
    n = len(est.frames_used)
    level = 0 if n >= t.frames_good else (1 if n >= t.frames_redo else 2)
    levels.append(level)
    findings.append(f"{n} frames used, {len(est.frames_rejected)} rejected")
    if level:
        advice.append(f"Give at least {t.frames_good} frames inside the field (not the headland).")
    if math.isfinite(est.rms_px):
        level = 0 if est.rms_px <= t.rms_good_px else (1 if est.rms_px <= t.rms_redo_px else 2)
        levels.append(level)
        findings.append(f"plants {est.rms_px:.2f} px from the rows (good ≤ {t.rms_good_px:g})")
        if level:
            advice.append("The rows are not straight and parallel here (curves, uneven ground?) or the "
                          "intrinsics are wrong.")
    dis = est.extra.get("disagreement_sigma")
    if dis:
        worst_p = max(dis, key=lambda p: dis[p] if math.isfinite(dis[p]) else -1)
        worst = dis[worst_p]
        if math.isfinite(worst):
            level = 0 if worst <= t.disagreement_good_sigma else (1 if worst <= t.disagreement_redo_sigma else 2)
            levels.append(level)
            findings.append(f"rows and reconstruction agree within {worst:.1f} σ (worst: {worst_p})")
            if level:
                advice.append("The two methods disagree: check the intrinsics (focal length) and the row spacing.")
    return Verdict(LEVELS[max(levels)], tuple(findings), tuple(advice))


def estimate_metadata(est: MountEstimate, verdict: Verdict, source: str) -> dict:
    """The camera file's information keys for a self-calibrated mount (``source``, ``notes``, ``verdict``)."""
    parts = [f"mount self-calibrated from crop rows ({est.method}): {est.line()}",
             f"{len(est.frames_used)} frames used, {len(est.frames_rejected)} rejected",
             f"residual {est.rms_px:.2f} px"]
    if "disagreement_sigma" in est.extra:
        for method, vals in est.extra["parts"].items():
            s = est.extra["parts_std"][method]
            parts.append(f"{method}: " + ", ".join(f"{p} {vals[p]:.3f} ± {s[p]:.3f}" for p in PARAMS))
    if "focal_px" in est.extra:
        parts.append(f"focal length from the reconstruction {est.extra['focal_px']:.1f} px")
    parts.extend(est.notes)
    return {"source": source[:200], "notes": "; ".join(parts), "verdict": verdict.line()}


# ------------------------------------------------------------------------------------------- the online check

@dataclass(frozen=True)
class MountCheckConfig:
    """How often and against what the online mount check runs.

    Attributes:
        every: observe every this-many frames; window: estimate from the last this-many observations;
        estimate_every: re-estimate after this many new observations.
        sigma: warn when a parameter moved more than this many combined standard deviations ...
        min_pitch_deg, min_roll_deg, min_height_frac: ... and by more than this (never warn on noise alone).
        consecutive: ... in this many estimates in a row.
    """

    every: int = 15
    window: int = 8
    estimate_every: int = 2
    sigma: float = 3.0
    min_pitch_deg: float = 0.6
    min_roll_deg: float = 0.6
    min_height_frac: float = 0.03
    consecutive: int = 2


class MountCheck(RunObserver):
    """Online drift check of the mount during ``cropline offset`` (calibrated mode).

    Every :attr:`MountCheckConfig.every`-th frame is handed (a copy) to a worker thread, which finds its plants and
    rows and, every :attr:`~MountCheckConfig.estimate_every` observations, runs the row estimator on the last
    :attr:`~MountCheckConfig.window` of them — from the vanishing point, not from the calibrated mount (started
    there, a fit 1.5° off stays in a local minimum). The pipeline's thread only copies the frame; a worker that
    falls behind makes the hand-over wait (file runs stay deterministic; the worker needs well under 15 frames'
    time per observation). When pitch, roll or height has moved beyond both the calibration's and the window's
    uncertainty (and a minimum change), for :attr:`~MountCheckConfig.consecutive` estimates in a row, the run gets
    a warning (the hitch was raised, the camera knocked). Writes ``mount_check.csv`` into the run folder and
    ``summary.extra["mount_check"]``. Yaw is not checked: over a short window it follows the tractor's heading.
    """

    name = "mount check"

    def __init__(self, row_spacing_mm: float, calibration_std: dict[str, float] | None = None,
                 config: MountCheckConfig = MountCheckConfig()) -> None:
        self.spacing = float(row_spacing_mm)
        self.cal_std = dict(calibration_std or {})
        self.cfg = config
        self.obs: list[FrameObservation] = []
        self.model: CameraModel | None = None
        self.rows = None
        self.records: list[dict] = []
        self.flagged_frame: int | None = None
        self.flag_text = ""
        self.error = ""
        self._streak = 0
        self._new = 0
        self._csv = None
        self._writer = None
        self._queue = None
        self._thread = None

    def start(self, info: dict) -> None:
        import queue
        import threading

        from cropline.rows.image_rows import ImageRowDetector

        self.model = info.get("camera")
        if self.model is None:
            raise InputError("the mount check needs a calibrated camera (--calib)")
        self.rows = ImageRowDetector()
        folder = info.get("folder")
        if folder is not None:
            self._csv = open(Path(folder) / "mount_check.csv", "w", newline="")
            self._writer = csv.writer(self._csv)
            self._writer.writerow(["frame", "frames_used", "height_mm", "height_std_mm", "pitch_deg",
                                   "pitch_std_deg", "roll_deg", "roll_std_deg", "yaw_deg", "d_height_mm",
                                   "d_pitch_deg", "d_roll_deg", "drift"])
        self._queue = queue.Queue(maxsize=4)
        self._thread = threading.Thread(target=self._work, name="mount-check", daemon=True)
        self._thread.start()

    def frame(self, image_bgr, result, row) -> None:
        if image_bgr is None or result.index % self.cfg.every:
            return
        if self.error:
            raise RuntimeError(self.error)
        self._queue.put((result.index, image_bgr.copy()))

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                self._observe(*item)
            except Exception as exc:  # noqa: BLE001 - reported through frame()/close(), never kills the run
                self.error = f"{type(exc).__name__}: {exc}"
                return

    def _observe(self, index: int, image_bgr: np.ndarray) -> None:
        self.obs.append(observe_frame(image_bgr, index, None, self.rows))
        self.obs = self.obs[-self.cfg.window:]
        self._new += 1
        if self._new >= self.cfg.estimate_every and len(self.obs) >= max(4, self.cfg.window // 2):
            self._new = 0
            self._estimate(index)

    def _estimate(self, frame_index: int) -> None:
        ref = self.model.mount
        cfg_sc = SelfCalConfig(jackknife_blocks=4, reassign_rounds=2)
        try:
            est = estimate_mount_from_rows(self.model.intrinsics, self.spacing, self.obs, config=cfg_sc,
                                           lateral_mm=ref.lateral_mm, forward_mm=ref.forward_mm)
        except InputError:
            return
        c = self.cfg
        d = {"height_mm": est.mount.height_mm - ref.height_mm, "pitch_deg": est.mount.pitch_deg - ref.pitch_deg,
             "roll_deg": est.mount.roll_deg - ref.roll_deg}
        minimum = {"height_mm": c.min_height_frac * ref.height_mm, "pitch_deg": c.min_pitch_deg,
                   "roll_deg": c.min_roll_deg}
        moved = []
        for p, delta in d.items():
            sig = math.hypot(est.std[p], self.cal_std.get(p, 0.0))
            if abs(delta) > max(c.sigma * sig, minimum[p]):
                moved.append(f"{p.split('_')[0]} {delta:+.2f}{'°' if p.endswith('deg') else ' mm'}")
        drift = bool(moved)
        self._streak = self._streak + 1 if drift else 0
        rec = {"frame": frame_index, "frames_used": len(est.frames_used),
               **{p: float(getattr(est.mount, p)) for p in PARAMS}, "std": dict(est.std), "delta": d,
               "drift": drift}
        self.records.append(rec)
        if self._writer is not None:
            m, s = est.mount, est.std
            self._writer.writerow([frame_index, len(est.frames_used), f"{m.height_mm:.1f}", f"{s['height_mm']:.1f}",
                                   f"{m.pitch_deg:.3f}", f"{s['pitch_deg']:.3f}", f"{m.roll_deg:.3f}",
                                   f"{s['roll_deg']:.3f}", f"{m.yaw_deg:.3f}", f"{d['height_mm']:.1f}",
                                   f"{d['pitch_deg']:.3f}", f"{d['roll_deg']:.3f}", int(drift)])
            self._csv.flush()
        if drift and self._streak >= c.consecutive and self.flagged_frame is None:
            self.flagged_frame = frame_index
            self.flag_text = ", ".join(moved)

    def close(self, summary: RunSummary) -> None:
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
        if self._csv is not None:
            self._csv.close()
            summary.outputs["mount_check"] = str(Path(summary.outputs.get("csv", "offsets.csv")).parent
                                                 / "mount_check.csv")
        last = self.records[-1] if self.records else None
        summary.extra["mount_check"] = {
            "estimates": len(self.records), "flagged_frame": self.flagged_frame, "drift": self.flag_text,
            "last": None if last is None else {k: last[k] for k in ("frame", *PARAMS)},
            "calibrated": {p: float(getattr(self.model.mount, p)) for p in PARAMS} if self.model else None,
            "error": self.error,
        }
        if not self.records and not self.error:
            need = max(4, self.cfg.window // 2) * self.cfg.every
            summary.extra["mount_check"]["note"] = f"no estimate: the check needs about {need} frames"
            summary.warnings.append(f"mount check: no estimate made (the run is shorter than the ~{need} frames "
                                    "it needs, or no frame showed rows)")
        if self.error:
            summary.warnings.append(f"mount check stopped: {self.error}")
        if self.flagged_frame is not None:
            summary.warnings.append(f"mount check: the camera mount has moved since calibration (from frame "
                                    f"{self.flagged_frame}: {self.flag_text}); recalibrate with "
                                    "`cropline calibrate mount --from-video`")


def calibration_std_from_metadata(metadata: dict) -> dict[str, float]:
    """The ``± σ`` values a self-calibrated camera file's ``notes`` carry (empty when there are none)."""
    import re

    text = str(metadata.get("notes", ""))
    out = {}
    for name, key in (("height", "height_mm"), ("pitch", "pitch_deg"), ("roll", "roll_deg"), ("yaw", "yaw_deg")):
        found = re.search(rf"{name} [-+0-9.]+ ± ([0-9.]+)", text)
        if found:
            out[key] = float(found.group(1))
    return out


def observations_from_frames(frames: Iterable[tuple[int, np.ndarray]], detector=None) -> list[FrameObservation]:
    """:func:`observe_frame` over ``(index, image)`` pairs (e.g. two drives' frames concatenated)."""
    from cropline.rows.image_rows import ImageRowDetector

    rows = ImageRowDetector()
    return [observe_frame(img, i, detector, rows) for i, img in frames]



# ------------------------------------------------------------------------------------------------ the command

@dataclass(frozen=True)
class FromVideoResult:
    """What ``cropline calibrate mount --from-video`` computed and wrote."""

    estimate: MountEstimate
    verdict: Verdict
    rows: MountEstimate | None
    colmap: MountEstimate | None
    colmap_error: str
    written: Path | None
    camera: object


def calibrate_mount_from_video(video: str | Path, out_path: str | Path, *, camera=None, row_spacing_mm: float,
                               every: int = 3, start: int = 0, max_frames: int = 60, use_colmap: bool | None = None,
                               speed_kmh: float | None = None, focal_guess_px: float | None = None,
                               colmap_frames: int = 24, fmt: str = "opencv", force: bool = False,
                               progress: bool = True, accept_poor: bool = False) -> FromVideoResult:
    """The third way of ``calibrate mount``: rows (always, when intrinsics are known) and pycolmap (when
    installed; required without intrinsics), combined, judged and written as a camera file.

    ``camera``: a :class:`~cropline.geometry.camfile.CameraFile` with the intrinsics, or ``None`` (pycolmap then
    refines a guessed focal length, ``focal_guess_px`` or 1.2 × the image width). ``use_colmap``: ``None`` runs
    it when pycolmap is installed.
    """
    from cropline.calib.mount import write_mount
    from cropline.geometry.camfile import CameraFile

    rows_est = colmap_est = None
    colmap_error = ""
    if use_colmap is None:
        try:
            import pycolmap  # noqa: F401
            use_colmap = True
        except ImportError:
            use_colmap = False
    intr = None if camera is None else _match_size(camera.intrinsics, video)
    lateral = camera.mount.lateral_mm if camera is not None and camera.mount is not None else 0.0
    forward = camera.mount.forward_mm if camera is not None and camera.mount is not None else 0.0
    if use_colmap or intr is None:
        try:
            from cropline.calib.colmap import estimate_mount_colmap

            gaps = list(dict.fromkeys((max(1, every), max(1, every // 2))))
            for i, gap in enumerate(gaps):  # a bent reconstruction (too wide a gap) is retried with a shorter one
                try:
                    colmap_est = estimate_mount_colmap(video, row_spacing_mm, intrinsics=intr, speed_kmh=speed_kmh,
                                                       focal_guess_px=focal_guess_px, every=gap, start=start,
                                                       max_frames=colmap_frames, progress=progress,
                                                       lateral_mm=lateral, forward_mm=forward)
                    break
                except RuntimeError:
                    if i == len(gaps) - 1:
                        raise
        except (ImportError, InputError, RuntimeError, ValueError) as exc:
            if intr is None:
                raise InputError(f"without --calib the focal length must come from pycolmap, which failed: {exc}",
                                 hint="give the intrinsics with --calib (from `cropline calibrate intrinsics`)") from None
            colmap_error = f"{type(exc).__name__}: {exc}"
    if intr is None:
        intr = colmap_est.extra["intrinsics"]
    try:
        rows_est = estimate_mount_from_video(video, intr, row_spacing_mm, every=every, start=start,
                                             max_frames=max_frames, lateral_mm=lateral, forward_mm=forward,
                                             progress=progress)
    except InputError:
        if colmap_est is None:
            raise
    if rows_est is not None and colmap_est is not None:
        final = combine_estimates(rows_est, colmap_est)
        if "focal_px" in colmap_est.extra:
            final.extra["focal_px"] = colmap_est.extra["focal_px"]
    else:
        final = rows_est if rows_est is not None else colmap_est
    verdict = judge_mount(final)
    if camera is None:
        camera = CameraFile(intr, None, camera_name="selfcal")
    elif camera.intrinsics.size != intr.size:
        camera = replace(camera, intrinsics=intr)
    written = None
    if verdict.ok or accept_poor:
        meta = estimate_metadata(final, verdict, str(video))
        camera_out = replace(camera, metadata={**camera.metadata, "source": meta["source"],
                                               "verdict": meta["verdict"]})
        written = write_mount(camera_out, final.mount, out_path, fmt=fmt, force=force, note=meta["notes"])
    return FromVideoResult(final, verdict, rows_est, colmap_est, colmap_error, written, camera)


def print_from_video(result: FromVideoResult, echo=print) -> None:
    """The terminal report of ``calibrate mount --from-video``: each estimate ± σ, the combination, the verdict."""
    for label, est in (("rows", result.rows), ("pycolmap", result.colmap)):
        if est is not None:
            echo(f"{label:9s}: {est.line()}" + (f"; focal {est.extra['focal_px']:.1f} px" if "focal_px" in est.extra
                                                 else ""))
    if result.colmap_error:
        echo(f"pycolmap : not used ({result.colmap_error})")
    est = result.estimate
    if est.method == "combined":
        dis = est.extra["disagreement_sigma"]
        echo("combined : " + est.line() + "  (rows vs pycolmap: "
             + ", ".join(f"{p.split('_')[0]} {dis[p]:.1f}σ" for p in PARAMS) + ")")
    m = est.mount
    echo(f"mount    : height {m.height_mm:.1f} ± {est.std['height_mm']:.1f} mm, pitch {m.pitch_deg:.3f} ± "
         f"{est.std['pitch_deg']:.3f}°, roll {m.roll_deg:.3f} ± {est.std['roll_deg']:.3f}°, yaw {m.yaw_deg:.3f} ± "
         f"{est.std['yaw_deg']:.3f}° (relative to the rows), lateral {m.lateral_mm:.1f} mm and forward "
         f"{m.forward_mm:.1f} mm kept (not observable)")
    echo(f"frames   : {len(est.frames_used)} used, {len(est.frames_rejected)} rejected"
         + (f" (e.g. frame {next(iter(est.rejected_reasons))}: {next(iter(est.rejected_reasons.values()))})"
            if est.rejected_reasons else "") + f"; plants {est.rms_px:.2f} px from the rows")
    for note in est.notes[:2]:
        echo(f"note     : {note}")
    echo(f"verdict {result.verdict.line()}")
    if result.written is not None:
        echo(f"wrote {result.written}")
