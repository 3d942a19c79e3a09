"""The per-frame pipeline: image → detections → plant points → ground → rows → offset → filter.

:class:`OffsetPipeline` composes the stages and times each one; it does no I/O. Each stage is a plain function
of the modules it calls, so a benchmark or a test can run any of them alone.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from cropline.detect.base import Detections, Detector
from cropline.geometry.camera import CameraModel
from cropline.offset.filter import FilterConfig, FilterOutput, OffsetFilter
from cropline.offset.measure import OffsetMeasurement, measure_offset
from cropline.rows.fit import UNASSIGNED, FitMethod, RowFit, RowFitConfig, fit_rows, row_contrast
from cropline.rows.ground_map import GroundMap
from cropline.rows.height import (
    HeightEstimate,
    HeightTracker,
    estimate_point_height,
    height_contradiction,
    plausible_height_range_mm,
    shift_points_to_height,
)
from cropline.rows.odometry import turn_between
from cropline.rows.paper import PaperOffset, paper_offset
from cropline.rows.points import (
    DEFAULT_POINT_HEIGHT_MM,
    POINT_HEIGHT_FRACTION,
    Anchor,
    PlantPoints,
    anchor_height_mm,
    estimate_plant_height_mm,
    plant_points,
)
from cropline.rows.spacing import check_spacing

STAGES = ("decode", "detect", "project", "fit", "filter")
# frame status values (the CSV's ``status`` column): why a frame gave no measurement
OK, NO_PLANTS, NO_ROWS, BAD_FRAME, BLACK_FRAME = "ok", "no_plants", "no_rows", "bad_frame", "black_frame"
TOO_SMALL, NO_COLOUR = "too_small", "no_colour"
#: The frame's rows contradict the configured spacing: they fit it only at a plant point height the plants cannot
#: have (:func:`~cropline.rows.height.height_contradiction`), or its points show another spacing
#: (:func:`~cropline.rows.spacing.check_spacing`). The spacing or the mount height is wrong, or these are no rows.
SCALE_CONTRADICTION = "scale_contradiction"
#: How a SCALE_CONTRADICTION message from the spacing check starts (the run's summary prefers one: it names a
#: spacing); the height check's starts otherwise.
SPACING_MESSAGE_PREFIX = "the rows look"
#: With the row-based height, the plants' height is measured from their boxes every this many frames (0.3 ms
#: each) and the median of the last ``BOX_HEIGHT_KEEP`` bounds the plant point's (``plausible_height_range_mm``).
BOX_HEIGHT_EVERY = 10
BOX_HEIGHT_KEEP = 9
#: Fits whose row contrast is below this get the spacing check (:func:`~cropline.rows.spacing.check_spacing`,
#: 0.2–0.5 ms): rows that gather the points this well keep their spacing (the default field: 0.6–0.9).
SPACING_CHECK_BELOW_CONTRAST = 0.6
#: Every status :func:`frame_problem` can return (a frame that cannot be measured at all).
FRAME_PROBLEMS = (BAD_FRAME, TOO_SMALL, BLACK_FRAME, NO_COLOUR)
BLACK_LEVEL = 12.0  # mean grey level below which a frame is treated as black (lens cap, tunnel, dead sensor)
#: Smallest frame side that is measured. At 64 px the image-row detector still has 32 bands of 2 px and a comb
#: period of at least 2 px (it rejects anything finer), three rows in view are ≥ 10 px apart, and a 640-px YOLO
#: input is an upsampling of 10×; below that a detector sees interpolation blur, not plants (a 16×16 video gave
#: "tracking" with a YOLO detector on pure noise).
MIN_FRAME_SIDE_PX = 64
#: A detector is not asked to upsample a frame more than this: its minimum side is ``img_size / MAX_UPSAMPLE``.
MAX_UPSAMPLE = 10.0
#: Colour test (on a subsample of about 160 × 120 pixels): a frame is colourless when at most 1 % of the pixels have
#: a chroma ``max(B, G, R) − min(B, G, R)`` above ``NO_COLOUR_CHROMA`` grey levels (equal channels up to codec
#: rounding: a grayscale video written by OpenCV decodes with 0–3), or when the colour is one uniform tint over a
#: textured image (the std of both ``R − G`` and ``B − G`` below ``NO_COLOUR_TINT_STD`` while the grey level
#: varies by more than ``NO_COLOUR_TEXTURE_STD``). Field frames measured 40–80 (p99 chroma) and 4–16 (tint std).
NO_COLOUR_CHROMA = 6
NO_COLOUR_TINT_STD = 0.5
NO_COLOUR_TEXTURE_STD = 4.0


def min_frame_side_px(detector: object | None = None) -> int:
    """The smallest frame side measured for ``detector``: :data:`MIN_FRAME_SIDE_PX`, or more for a network whose
    input (``img_size``) would upsample the frame by over :data:`MAX_UPSAMPLE`."""
    img_size = getattr(detector, "img_size", None)
    try:
        need = math.ceil(float(img_size) / MAX_UPSAMPLE) if img_size else 0
    except (TypeError, ValueError):
        need = 0
    return max(MIN_FRAME_SIDE_PX, need)


def _bgr8(image: np.ndarray) -> bool:
    """An 8-bit 3-channel frame: the frame checks take their OpenCV paths for it."""
    return image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3


def _subsample(image: np.ndarray) -> np.ndarray:
    """About 160 × 120 pixels of ``image`` (every ``step``-th row and column): the frame checks cost ~0.05 ms at
    640×480 and ~0.3 ms at 1080p instead of 5 ms, and a mean or a 1 % fraction over 19 000 pixels is as telling as
    over 2 million. A contiguous 8-bit colour frame is picked by OpenCV (the same pixels, a whole number of steps:
    NumPy's strided copy of 3-byte pixels took 76 µs of the checks' 150 at 640×480)."""
    h, w = image.shape[:2]
    step = max(1, min(h // 120, w // 160))
    if step > 1 and _bgr8(image) and image.flags.c_contiguous:
        hs, ws = h // step, w // step
        return cv2.resize(image[: hs * step, : ws * step], (ws, hs), interpolation=cv2.INTER_NEAREST)
    return image[::step, ::step]


def _colourless(sample: np.ndarray) -> bool:
    if _bgr8(sample) and sample.flags.c_contiguous:  # OpenCV: the same test, a fifth of the time
        b, g, r = cv2.split(sample)
        chroma = cv2.subtract(cv2.max(cv2.max(b, g), r), cv2.min(cv2.min(b, g), r))
        if cv2.countNonZero(cv2.threshold(chroma, NO_COLOUR_CHROMA, 255, cv2.THRESH_BINARY)[1]) <= 0.01 * chroma.size:
            return True

        def std(x: np.ndarray, y: np.ndarray | None = None) -> float:
            return float(cv2.meanStdDev(x if y is None else cv2.subtract(x, y, dtype=cv2.CV_16S))[1][0, 0])

        return std(r, g) < NO_COLOUR_TINT_STD and std(b, g) < NO_COLOUR_TINT_STD and std(g) > NO_COLOUR_TEXTURE_STD
    b, g, r = (sample[..., k].astype(np.int16) for k in range(3))
    chroma = np.maximum(np.maximum(b, g), r) - np.minimum(np.minimum(b, g), r)
    if np.count_nonzero(chroma > NO_COLOUR_CHROMA) <= 0.01 * chroma.size:
        return True
    return bool(np.std(r - g) < NO_COLOUR_TINT_STD and np.std(b - g) < NO_COLOUR_TINT_STD
                and np.std(g) > NO_COLOUR_TEXTURE_STD)


def frame_problem(image_bgr: np.ndarray | None, error: str = "", *,
                  min_side_px: int = MIN_FRAME_SIDE_PX) -> tuple[str, str] | None:
    """``(status, reason)`` when a frame cannot be measured at all, else ``None``.

    Statuses, checked in this order: ``bad_frame`` (undecodable, empty, or not an ``(H, W, 3)`` array),
    ``too_small`` (a side below ``min_side_px``, see :data:`MIN_FRAME_SIDE_PX` and :func:`min_frame_side_px`),
    ``black_frame`` (mean below :data:`BLACK_LEVEL`, on the subsample) and ``no_colour`` (grayscale: no vegetation index exists, and
    the project's detectors are trained on colour; see :data:`NO_COLOUR_CHROMA`). A single-channel array is
    ``no_colour`` too. Shared by the ground-plane and the image-space pipelines so both mark such frames the same
    way; such a frame never reaches the detector, and the filter coasts, then reports the row lost.
    """
    if image_bgr is None or not isinstance(image_bgr, np.ndarray) or image_bgr.size == 0:
        return BAD_FRAME, error or "frame could not be decoded"
    if image_bgr.ndim not in (2, 3) or (image_bgr.ndim == 3 and image_bgr.shape[2] not in (1, 3)):
        return BAD_FRAME, f"frame has shape {image_bgr.shape}, expected (H, W, 3) BGR"
    h, w = image_bgr.shape[:2]
    if min(h, w) < min_side_px:
        return TOO_SMALL, f"frame {w}x{h} is smaller than {min_side_px} px on a side: too small to find plants and rows"
    sample = _subsample(image_bgr)
    # cv2.sumElems, not cv2.mean: the same mean, a twentieth of the time on a 160×120 colour sample
    mean = sum(cv2.sumElems(sample)[:3]) / (3 * sample.shape[0] * sample.shape[1]) if _bgr8(sample) \
        else float(sample.mean())
    if mean < BLACK_LEVEL:
        return BLACK_FRAME, "black frame"
    if image_bgr.ndim == 2 or image_bgr.shape[2] == 1 or _colourless(sample):
        return NO_COLOUR, "grayscale frame: no colour, so no vegetation index (the detectors need colour)"
    return None


@dataclass(frozen=True)
class PipelineConfig:
    """How the pipeline runs (all units in names).

    Attributes:
        fit_method: row fit (see :mod:`cropline.rows.fit`).
        anchor: plant point — ``"mask"`` (the mask's thickest point when the detector has a mask, else the box
            bottom; default), ``"bottom"`` (box bottom on the ground) or ``"center"`` (the paper's box centre);
            see :mod:`cropline.rows.points`.
        point_height_mm: height above the ground of the ``"mask"`` and ``"center"`` points; ``None`` (default):
            estimated (``height_estimator``).
        height_estimator: ``"rows"`` (default) — the height that makes the joint fit's rows keep their known
            spacing (:mod:`cropline.rows.height`: no plant-shape model), smoothed over frames, starting from the
            box estimate; a frame whose estimate moved the height by more than ``height_refit_mm`` is fitted
            again at the new height. ``"boxes"`` — a fixed fraction of the plants' height measured from their
            boxes (:func:`~cropline.rows.points.estimate_plant_height_mm`, assumes upright plants), smoothed with
            weight ``height_smoothing``, starting from ``DEFAULT_POINT_HEIGHT_MM``.
        implement_xy_tractor_mm: where the offset is evaluated (the implement's reference point).
        speed_mps: forward speed for the filter's motion model (``None``: unknown).
        max_range_mm: ignore plants farther ahead than this.
        ground_map_mm: keep plant points that have left the view, up to this far behind its near edge, carried
            along by ``speed_mps`` and the yaw rate given to :meth:`OffsetPipeline.process` (or measured on the
            plants, ``ground_map_yaw``), and fit the rows on them too (:mod:`cropline.rows.ground_map`: a longer
            baseline, and plants at the implement). 0 (default here): off; ``cropline offset`` keeps
            :data:`cropline.rows.ground_map.DEFAULT_LENGTH_MM`. Frames whose motion is unknown clear the map and
            fit on their own points.
        ground_map_margin_mm: the map takes each plant from the frame that saw it this far beyond the view's
            near edge (a plant cut by the image border is not measured well).
        ground_map_yaw: where the map's turn comes from on frames given no yaw rate: ``"gyro"`` (default:
            nowhere, the map is cleared and those frames fit on their own points) or ``"points"`` (the plants this
            frame and the previous one both saw, :func:`cropline.rows.odometry.turn_between`: no gyro needed).
    """

    fit_method: FitMethod = "joint"
    anchor: Anchor = "mask"
    point_height_mm: float | None = None
    height_smoothing: float = 0.03
    height_estimator: str = "rows"
    height_refit_mm: float = 3.0
    row: RowFitConfig = field(default_factory=RowFitConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    implement_xy_tractor_mm: tuple[float, float] = (0.0, 0.0)
    speed_mps: float | None = None
    max_range_mm: float = 12_000.0
    ground_map_mm: float = 0.0
    ground_map_margin_mm: float = 0.0
    ground_map_yaw: str = "gyro"

    def __post_init__(self) -> None:
        if self.ground_map_yaw not in ("gyro", "points"):
            raise ValueError(f"ground_map_yaw must be 'gyro' or 'points', got {self.ground_map_yaw!r}")


@dataclass(frozen=True)
class FrameResult:
    """Everything one frame produced; ``latency_ms`` maps each stage in :data:`STAGES` to milliseconds."""

    index: int
    time_s: float
    status: str
    detections: Detections
    points: PlantPoints | None
    fit: RowFit | None
    measurement: OffsetMeasurement | None
    output: FilterOutput
    paper: PaperOffset | None
    latency_ms: dict[str, float]
    message: str = ""
    image_rows: object | None = None  # cropline.rows.image_rows.ImageRows in image-space mode
    point_height_mm: float = math.nan  # the plant point's height used for this frame (ground-plane mode)
    height: HeightEstimate | None = None  # this frame's own estimate of it (height_estimator="rows")
    map_points: int = 0  # plant points from the ground map in this frame's fit (PipelineConfig.ground_map_mm)


class OffsetPipeline:
    """Stateful across frames (the filter); one instance per video or camera."""

    def __init__(self, detector: Detector, model: CameraModel, config: PipelineConfig | None = None) -> None:
        self.detector = detector
        self.model = model
        self.config = config or PipelineConfig()
        self.filter = OffsetFilter(self.config.filter, row_spacing_mm=self.config.row.row_spacing_mm,
                                   lever_arm_mm=float(self.config.implement_xy_tractor_mm[1]))
        # the box estimate of the plants' height (point_height_mm None): smoothed with height_estimator="boxes";
        # with "rows" the first one seeds the row-based tracker and no more are computed
        self.plant_height_mm: float | None = None
        self.height_tracker: HeightTracker | None = None  # height_estimator="rows"
        self._box_heights: list[float] = []  # with "rows": the last box estimates, which bound its height
        self._frames_seen = 0
        self.min_side_px = min_frame_side_px(detector)
        self.ground_map = (GroundMap(self.config.ground_map_mm, strip_margin_mm=self.config.ground_map_margin_mm)
                           if self.config.ground_map_mm > 0 else None)
        self._odometry_last: tuple[float, np.ndarray] | None = None  # ground_map_yaw="points": the last frame's
        self._odometry_rate_dps = 0.0  # and the last turn rate the plants gave
        intr = model.intrinsics
        centre = np.array([[intr.cx, intr.cy]])
        res = model.ground_resolution_mm_per_px(centre)[0, 0]
        # the paper's R (px/mm) at the image centre, where its Eq. 8 measures the row
        self.paper_resolution_px_per_mm = 1.0 / res if np.isfinite(res) and res > 0 else math.nan

    def _point_height(self, dets: Detections) -> float:
        """The plant point's height: fixed, or half the plants' height measured in this and earlier frames."""
        cfg = self.config
        if cfg.point_height_mm is not None:
            return cfg.point_height_mm
        self._frames_seen += 1
        if self.height_tracker is not None:  # the box estimate seeds the row-based one, then bounds it
            if self._frames_seen % BOX_HEIGHT_EVERY == 0:
                self._add_box_height(estimate_plant_height_mm(dets, self.model))
            return self.height_tracker.height_mm
        measured = estimate_plant_height_mm(dets, self.model)
        self._add_box_height(measured)
        if measured is not None:
            a = cfg.height_smoothing
            self.plant_height_mm = measured if self.plant_height_mm is None else (
                (1 - a) * self.plant_height_mm + a * measured)
        if self.plant_height_mm is None:
            return DEFAULT_POINT_HEIGHT_MM
        guess = POINT_HEIGHT_FRACTION[cfg.anchor] * self.plant_height_mm
        if cfg.height_estimator != "rows":
            return guess
        if self.height_tracker is None:
            self.height_tracker = HeightTracker(guess)
            self.height_tracker.bounds = plausible_height_range_mm(self._box_plant_height())
        return self.height_tracker.height_mm

    def _add_box_height(self, measured: float | None) -> None:
        if measured is not None and math.isfinite(measured):
            self._box_heights = [*self._box_heights[-(BOX_HEIGHT_KEEP - 1):], float(measured)]
            if self.height_tracker is not None:
                self.height_tracker.bounds = plausible_height_range_mm(self._box_plant_height())

    def _box_plant_height(self) -> float | None:
        """The plants' height from their boxes: the median of the last few measurements (None: none yet)."""
        return float(np.median(self._box_heights)) if self._box_heights else None

    def _near_edge_mm(self, z_mm: float) -> float:
        """Forward distance of the view's near edge on the plane ``Z = z_mm``: the farthest ground point of the
        bottom image row, so that a strip behind it is out of view across the whole width."""
        intr = self.model.intrinsics
        u = np.linspace(0.0, intr.width_px, 9)
        xy = self.model.pixel_to_plane(np.column_stack((u, np.full_like(u, intr.height_px))), z_mm)
        y = xy[np.isfinite(xy[:, 1]), 1]
        return float(y.max()) if len(y) else math.inf

    def _fit_with_height(self, pts: PlantPoints, z_mm: float, reference: tuple[float, float],
                         slope_prior: float | None, index: int,
                         extra: tuple[np.ndarray, np.ndarray] | None = None
                         ) -> tuple[PlantPoints, RowFit, HeightEstimate | None, float, str | None]:
        """Fit the rows; with the row-based height estimator, estimate the point height from the fit, smooth it,
        and re-fit at the new height when it moved by more than ``height_refit_mm``. ``extra``: ground-map points
        ``(xy, weight)`` fitted with the frame's (after them in the fit's arrays), never moved by the height.
        The last item: why the frame's height cannot be the plants' (:func:`height_contradiction`), or None."""
        cfg = self.config
        prior = self.filter.curvature_prior()

        def fit(p: PlantPoints) -> RowFit:
            own = fit_rows(p.xy_tractor_mm, p.weight, method=cfg.fit_method, config=cfg.row,
                           reference_xy_mm=reference, slope_prior=slope_prior, seed=index, curvature_prior=prior)
            if extra is None or not len(extra[1]):
                return own
            # with the ground map: the frame's and the map's points together, line or curve as they say (a steep
            # camera's short view never supports a curve on its own); the frame's own curvature estimate for the
            # tracker, whose frames must stay independent (the map's points recur in frame after frame)
            n_map = len(extra[1])
            both = fit_rows(np.concatenate((p.xy_tractor_mm, extra[0])), np.concatenate((p.weight, extra[1])),
                            method=cfg.fit_method, config=cfg.row, reference_xy_mm=reference,
                            slope_prior=slope_prior, seed=index, curvature_prior=prior)
            if both.centre is None:  # keep the frame's own fit; the map points take no part
                return dataclasses.replace(own, row_index=np.concatenate((own.row_index, np.full(n_map, UNASSIGNED))),
                                           inlier=np.concatenate((own.inlier, np.zeros(n_map, bool))))
            # and the rows' contrast on the frame's own points: the map's few points behind the view span too short
            # a distance to fix a heading, so a comb fitted through them alone gathers them at any heading (tiny
            # seedlings among weeds: 0.24 with them where the frame's points gave 0.0–0.12 at every range)
            return dataclasses.replace(both, curvature_data_1pm=own.curvature_data_1pm,
                                       curvature_data_std_1pm=own.curvature_data_std_1pm,
                                       row_contrast=row_contrast(p.xy_tractor_mm, p.weight, both, cfg.row))

        result = fit(pts)
        tracker = self.height_tracker
        if (tracker is None or cfg.point_height_mm is not None or cfg.fit_method != "joint" or z_mm == 0.0
                or result.centre is None):
            return pts, result, None, z_mm, None
        cam = self.model.mount.position_tractor_mm
        est = estimate_point_height(pts.xy_tractor_mm, pts.weight, result, cfg.row.row_spacing_mm, z_mm, cam,
                                    inlier_mm=cfg.row.inlier_mm)
        contradiction = height_contradiction(est, tracker.bounds, cfg.row.row_spacing_mm, self._box_plant_height())
        if contradiction is not None:  # not the plants' height: the tracker keeps its own
            return pts, result, est, z_mm, contradiction
        new_z = tracker.update(est)
        if abs(new_z - z_mm) > cfg.height_refit_mm:
            xy = shift_points_to_height(pts.xy_tractor_mm, z_mm, new_z, cam)
            pts = PlantPoints(pts.uv_px, xy, pts.weight, pts.det_index)
            result = fit(pts)
            z_mm = new_z
        return pts, result, est, z_mm, None

    def _reference(self) -> tuple[tuple[float, float], float | None]:
        imp_x, imp_y = self.config.implement_xy_tractor_mm
        pred = self.filter.predicted()
        if pred is None:
            return (imp_x, imp_y), None
        offset_mm, heading_deg = pred
        return (imp_x - offset_mm, imp_y), -math.tan(math.radians(heading_deg))

    def process(self, image_bgr: np.ndarray | None, time_s: float, index: int = 0, decode_ms: float = 0.0,
                error: str = "", *, yaw_rate_dps: float | None = None) -> FrameResult:
        """Run every stage on one frame; a bad frame still advances the filter (it coasts). ``yaw_rate_dps``: the
        tractor's mean yaw rate since the previous frame (a gyro integrated over the interval, °/s, positive turning
        right), used by the ground map (``ground_map_mm``)."""
        cfg = self.config
        lat = dict.fromkeys(STAGES, 0.0)
        lat["decode"] = decode_ms
        empty = Detections.empty(getattr(self.detector, "names", ("maize",)))
        mapped = self._advance_map(time_s, yaw_rate_dps)
        problem = frame_problem(image_bgr, error, min_side_px=self.min_side_px)
        if problem is not None:
            return self._no_measurement(index, time_s, problem[0], empty, lat, problem[1])

        t0 = time.perf_counter()
        mask, mask_scale = None, (1.0, 1.0)
        analyse = getattr(self.detector, "analyse", None)
        if analyse is not None and cfg.anchor == "mask":  # the classical detector shares its vegetation mask
            comp = analyse(image_bgr)
            dets = comp.detections
            mask, mask_scale = comp.point_mask()
        else:
            dets = self.detector(image_bgr)
        t1 = time.perf_counter()
        height = self._point_height(dets)
        pts = plant_points(dets, self.model, anchor=cfg.anchor, mask=mask, point_height_mm=height,
                           max_range_mm=cfg.max_range_mm, mask_scale_uv=mask_scale)
        z_used = anchor_height_mm(cfg.anchor, height, mask is not None)
        t2 = time.perf_counter()
        lat["detect"], lat["project"] = (t1 - t0) * 1000, (t2 - t1) * 1000
        return self._from_points(pts, z_used, dets, index, time_s, lat, mapped)

    def process_points(self, points: PlantPoints, time_s: float, index: int = 0, *,
                       point_height_mm: float = 0.0, yaw_rate_dps: float | None = None) -> FrameResult:
        """The stages after detection for plant points from any source (another detector, a test's ground truth):
        rows, offset, filter (and the ground map), exactly as :meth:`process` runs them on its own points.
        ``point_height_mm``: the height the points' ground positions were computed at; it is used as given (the
        height estimators start from detections, which points do not carry), and there is no paper offset (it
        fits box centres)."""
        lat = dict.fromkeys(STAGES, 0.0)
        mapped = self._advance_map(time_s, yaw_rate_dps)
        dets = Detections.empty(getattr(self.detector, "names", ("maize",)))
        return self._from_points(points, float(point_height_mm), dets, index, time_s, lat, mapped)

    def _advance_map(self, time_s: float, yaw_rate_dps: float | None) -> bool | None:
        """Move the ground map to this frame: ``False`` without a map (or when the motion is unknown and it was
        cleared); ``None`` when the turn is to come from this frame's plant points (``ground_map_yaw="points"``,
        :meth:`_advance_map_by_points` once they are known)."""
        if self.ground_map is None:
            return False
        if yaw_rate_dps is None and self.config.ground_map_yaw == "points":
            return None
        return self.ground_map.advance(time_s, self.config.speed_mps, yaw_rate_dps)

    def _advance_map_by_points(self, time_s: float, xy_mm: np.ndarray) -> bool:
        """The map's move with the turn measured on the plants this frame and the previous one both saw."""
        prev, self._odometry_last = self._odometry_last, (time_s, xy_mm)
        v = self.config.speed_mps
        rate = None
        if prev is not None and v is not None and math.isfinite(v) and time_s > prev[0]:
            dt = time_s - prev[0]
            guess = math.radians(self._odometry_rate_dps * dt)  # the last turn rate: the first match's guess
            turn = turn_between(prev[1], xy_mm, v * 1000.0 * dt, guess_rad=guess)
            if turn is not None:
                rate = math.degrees(turn.dtheta_rad) / dt
        self._odometry_rate_dps = rate if rate is not None else 0.0
        return self.ground_map.advance(time_s, v, rate)

    def _from_points(self, pts: PlantPoints, z_used: float, dets: Detections, index: int, time_s: float,
                     lat: dict[str, float], mapped: bool | None) -> FrameResult:
        cfg = self.config
        t2 = time.perf_counter()
        if mapped is None:  # the turn from the plants (ground_map_yaw="points")
            mapped = self._advance_map_by_points(time_s, pts.xy_tractor_mm)
        if len(pts) == 0:
            return self._no_measurement(index, time_s, NO_PLANTS, dets, lat, "no plants detected", points=pts)
        reference, slope_prior = self._reference()
        extra, near = None, math.inf
        if mapped:
            near = self._near_edge_mm(z_used)
            extra = self.ground_map.behind(near, z_used)
        pts, fit, height_est, z_used, contradiction = self._fit_with_height(pts, z_used, reference, slope_prior,
                                                                             index, extra)
        n_map = 0 if extra is None else len(extra[1])
        xy_fit, w_fit = ((np.concatenate((pts.xy_tractor_mm, extra[0])), np.concatenate((pts.weight, extra[1])))
                         if n_map else (pts.xy_tractor_mm, pts.weight))
        contradiction = contradiction or self._spacing_contradiction(pts, fit, z_used)
        # a fit whose rows keep the spacing only at a height no plant has is not measured: its millimetres are
        # those of a wrongly scaled world (and the row nearest the implement may be a neighbour)
        meas = None if contradiction else measure_offset(fit, cfg.implement_xy_tractor_mm, cfg.row, xy_fit, w_fit)
        if n_map:  # the result's fit describes this frame's points (drawing, recording)
            fit = dataclasses.replace(fit, row_index=fit.row_index[:len(pts)], inlier=fit.inlier[:len(pts)])
        if mapped:
            self.ground_map.add(pts.xy_tractor_mm, pts.weight, near, z_used, self.model.mount.position_tractor_mm)
        paper = None
        if fit.centre is not None and np.isfinite(self.paper_resolution_px_per_mm) and len(dets):
            on_centre = fit.row_index == 0
            intr = self.model.intrinsics
            # the paper fits box centres (Eq. 5-6) of the middle row
            centres_uv = dets.centers_uv_px[pts.det_index[on_centre]]
            paper = paper_offset(centres_uv, (intr.width_px / 2, intr.height_px / 2), self.paper_resolution_px_per_mm)
        t3 = time.perf_counter()
        lat["fit"] = (t3 - t2) * 1000
        status = OK if meas is not None else SCALE_CONTRADICTION if contradiction else NO_ROWS
        out = self.filter.step(time_s, meas, speed_mps=cfg.speed_mps,
                               reason_if_none=contradiction or ("no target row found" if meas is None else ""))
        lat["filter"] = (time.perf_counter() - t3) * 1000
        return FrameResult(index, time_s, status, dets, pts, fit, meas, out, paper, lat, out.reason,
                           point_height_mm=z_used, height=height_est, map_points=n_map)

    def _spacing_contradiction(self, pts: PlantPoints, fit: RowFit, z_mm: float) -> str | None:
        """A message when this frame's own points show rows at another spacing than the configured one."""
        if not fit.rows or fit.row_contrast >= SPACING_CHECK_BELOW_CONTRAST:
            return None
        row = self.config.row
        check = check_spacing(pts.xy_tractor_mm, pts.weight, row.row_spacing_mm,
                              curvature_per_mm=getattr(fit.rows[0].line, "curvature_per_mm", 0.0),
                              max_heading_deg=row.max_heading_deg)
        if check is None or not check.contradicts:
            return None
        # the spacing as it would be with the plant point where the plants' boxes put it, not where the row-based
        # height was driven to make the configured spacing fit (a height is a scale about the camera's foot)
        plants, cam_h = self._box_plant_height(), float(self.model.mount.position_tractor_mm[2])
        z_ref = z_mm if plants is None or z_mm == 0.0 else POINT_HEIGHT_FRACTION[self.config.anchor] * plants
        seen_mm = check.other_mm * (cam_h - z_ref) / (cam_h - z_mm) if cam_h > max(z_ref, z_mm) else check.other_mm
        return (f"{SPACING_MESSAGE_PREFIX} {seen_mm:.0f} mm apart, not --row-spacing-mm {row.row_spacing_mm:g} (plant point at "
                f"{z_ref:.0f} mm)")

    def _no_measurement(self, index: int, time_s: float, status: str, dets: Detections, lat: dict[str, float],
                        reason: str, points: PlantPoints | None = None) -> FrameResult:
        t0 = time.perf_counter()
        out = self.filter.step(time_s, None, speed_mps=self.config.speed_mps, reason_if_none=reason)
        lat["filter"] = (time.perf_counter() - t0) * 1000
        return FrameResult(index, time_s, status, dets, points, None, None, out, None, lat, out.reason)
