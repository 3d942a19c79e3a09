"""Stereo calibration of two imagers (the D435's pair): extrinsics, baseline and rectification maps.

Each camera is first calibrated on its own (every view where it sees the board, with outlier rejection —
more views than the pairs alone); then ``cv2.stereoCalibrate`` solves the rotation and translation
``right_from_left`` on the pairs where both see it, with the intrinsics held fixed (robust, the default) or
refined jointly from those estimates (``joint=True``; OpenCV's stereo sample refines jointly, with
``same_focal``, fixed aspect and zero tangential distortion). Rectification is ``cv2.stereoRectify``; its quality
is measured as the RMS vertical disparity of the board corners after rectification (0 for a perfect pair).

Frames: ``X_right_mm = R · X_left_mm + T``; the baseline is ``|T|`` in the board's unit (mm, or squares with a
square size of 1).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from cropline.calib.board import Board
from cropline.calib.corners import BoardView, DetectionResult, DetectorOptions, RejectedView, detect_views
from cropline.calib.images import expand_inputs, iter_grey_images
from cropline.calib.intrinsics import (
    MIN_VIEWS,
    IntrinsicsResult,
    ModelOptions,
    OutlierOptions,
    calibrate_intrinsics,
)
from cropline.errors import InputError
from cropline.geometry.intrinsics import CameraIntrinsics

_STEREO_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)


@dataclass(frozen=True)
class Rectification:
    """``cv2.stereoRectify``'s output: rotations ``(3, 3)``, projections ``(3, 4)``, ``Q`` ``(4, 4)``, size (w, h)."""

    r_left: np.ndarray
    r_right: np.ndarray
    p_left: np.ndarray
    p_right: np.ndarray
    q: np.ndarray
    size: tuple[int, int]

    def maps(self, left: CameraIntrinsics, right: CameraIntrinsics) -> dict[str, np.ndarray]:
        """``cv2.remap`` tables: ``left_x, left_y, right_x, right_y``, each ``(h, w)`` float32 source pixels."""
        lx, ly = cv2.initUndistortRectifyMap(left.camera_matrix, left.dist_coeffs, self.r_left, self.p_left,
                                             self.size, cv2.CV_32FC1)
        rx, ry = cv2.initUndistortRectifyMap(right.camera_matrix, right.dist_coeffs, self.r_right, self.p_right,
                                             self.size, cv2.CV_32FC1)
        return {"left_x": lx, "left_y": ly, "right_x": rx, "right_y": ry}


@dataclass(frozen=True)
class StereoResult:
    """A calibrated pair.

    Attributes:
        left, right: the intrinsics used (refined ones when ``joint``).
        rotation_right_from_left: shape ``(3, 3)``; translation_right_from_left_mm: shape ``(3,)``.
        essential, fundamental: shape ``(3, 3)`` each.
        rms_px: stereo RMS reprojection error; per_pair_rms_px: shape ``(n, 2)`` (left, right).
        pairs: the ``(left, right)`` view names used; rejected: pairs left out and why.
        epipolar_rms_px: RMS vertical disparity of the corners after rectification.
        left_calibration, right_calibration: the single-camera results the pair started from.
    """

    left: CameraIntrinsics
    right: CameraIntrinsics
    rotation_right_from_left: np.ndarray
    translation_right_from_left_mm: np.ndarray
    essential: np.ndarray
    fundamental: np.ndarray
    rms_px: float
    per_pair_rms_px: np.ndarray
    pairs: tuple[tuple[str, str], ...]
    rejected: tuple[RejectedView, ...]
    rectification: Rectification
    epipolar_rms_px: float
    left_calibration: IntrinsicsResult
    right_calibration: IntrinsicsResult
    board: Board
    joint: bool

    @property
    def baseline_mm(self) -> float:
        """Distance between the optical centres, in the board's unit."""
        return float(np.linalg.norm(self.translation_right_from_left_mm))

    @property
    def verdict(self):
        """:func:`cropline.calib.verdict.judge_stereo` of this pair (``redo`` for a degenerate baseline)."""
        from cropline.calib.verdict import judge_stereo

        return judge_stereo(self)


def _key(path: Path) -> str:
    return "-".join(re.findall(r"\d+", path.stem))


def pair_files(left: Sequence[Path], right: Sequence[Path]) -> list[tuple[Path, Path]]:
    """Pair left and right images by the numbers in their names (``left07.jpg`` ↔ ``right07.jpg``), else by order.

    Raises :class:`InputError` naming the files that have no partner.
    """
    lk, rk = {_key(p): p for p in left}, {_key(p): p for p in right}
    if len(lk) == len(left) and len(rk) == len(right) and "" not in lk and "" not in rk:
        unpaired = sorted(str(lk[k]) for k in lk.keys() - rk.keys()) + sorted(str(rk[k]) for k in rk.keys() - lk.keys())
        if unpaired:
            raise InputError(f"{len(unpaired)} image(s) have no partner with the same number: {', '.join(unpaired[:6])}"
                             + (" …" if len(unpaired) > 6 else ""), hint="give the same frames for both cameras")
        return [(lk[k], rk[k]) for k in sorted(lk, key=lambda s: [int(x) for x in s.split("-")])]
    if len(left) != len(right):
        raise InputError(f"{len(left)} left but {len(right)} right images, and their names do not pair them by number",
                         hint="name them with matching frame numbers, e.g. left07.jpg and right07.jpg")
    return list(zip(sorted(left), sorted(right), strict=True))


def _expand_side(spec: str | Path | Sequence[str | Path]) -> list[Path]:
    """A folder, a glob pattern (``'data/left*.jpg'``), a file, or a list of them → image files."""
    items = [spec] if isinstance(spec, str | Path) else list(spec)
    out: list[Path] = []
    for item in items:
        text = str(item)
        if any(ch in text for ch in "*?["):
            base = Path(text).parent
            found = sorted(base.glob(Path(text).name))
            if not found:
                raise InputError("glob pattern matches no files", path=text)
            out.extend(found)
        else:
            out.extend(expand_inputs([item]))
    return out


def _subset(detection: DetectionResult, names: set[str]) -> DetectionResult:
    views = tuple(v for v in detection.views if v.name in names)
    return DetectionResult(views, (), detection.image_size, detection.board)


def _rectify(left: CameraIntrinsics, right: CameraIntrinsics, rot: np.ndarray, trans: np.ndarray) -> Rectification:
    r1, r2, p1, p2, q, _roi1, _roi2 = cv2.stereoRectify(left.camera_matrix, left.dist_coeffs, right.camera_matrix,
                                                        right.dist_coeffs, left.size, rot,
                                                        np.asarray(trans, np.float64).reshape(3, 1), alpha=0)
    return Rectification(r1, r2, p1, p2, q, left.size)


def epipolar_rms_px(left: CameraIntrinsics, right: CameraIntrinsics, rect: Rectification,
                    left_uv_px: np.ndarray, right_uv_px: np.ndarray) -> float:
    """RMS of ``v_left − v_right`` after rectification for matched points ``(N, 2)`` (px)."""
    a = cv2.undistortPoints(left_uv_px.reshape(-1, 1, 2), left.camera_matrix, left.dist_coeffs, R=rect.r_left,
                            P=rect.p_left).reshape(-1, 2)
    b = cv2.undistortPoints(right_uv_px.reshape(-1, 1, 2), right.camera_matrix, right.dist_coeffs, R=rect.r_right,
                            P=rect.p_right).reshape(-1, 2)
    return float(np.sqrt(np.mean((a[:, 1] - b[:, 1]) ** 2)))


def calibrate_stereo(left_spec, right_spec, board: Board, *, detector: DetectorOptions = DetectorOptions(),
                     model: ModelOptions = ModelOptions(), outliers: OutlierOptions = OutlierOptions(),
                     joint: bool = False, same_focal: bool = False, progress: bool = True) -> StereoResult:
    """Left and right images (folders, globs or files) → :class:`StereoResult`."""
    pairs = pair_files(_expand_side(left_spec), _expand_side(right_spec))
    no_dups = DetectorOptions(**{**detector.__dict__, "duplicate_fraction": 0.0})
    det_l = detect_views(iter_grey_images([p for p, _ in pairs]), board, no_dups, total=len(pairs),
                         progress=progress, desc="left corners")
    det_r = detect_views(iter_grey_images([p for _, p in pairs]), board, no_dups, total=len(pairs),
                         progress=progress, desc="right corners")
    by_l = {v.name: v for v in det_l.views}
    by_r = {v.name: v for v in det_r.views}
    reasons = {r.name: r.reason for r in det_l.rejected + det_r.rejected}
    used: list[tuple[BoardView, BoardView]] = []
    rejected: list[RejectedView] = []
    diag = float(np.hypot(*det_l.image_size))
    for lp, rp in pairs:
        lv, rv = by_l.get(str(lp)), by_r.get(str(rp))
        if lv is None or rv is None:
            why = "; ".join(f"{Path(n).name}: {reasons[n]}" for n in (str(lp), str(rp)) if n in reasons)
            rejected.append(RejectedView(f"{lp} | {rp}", why))
            continue
        dup = next((a.name for a, _ in used if np.mean(np.linalg.norm(a.corners_uv_px - lv.corners_uv_px, axis=1))
                    < detector.duplicate_fraction * diag), None)
        if dup is not None:
            rejected.append(RejectedView(f"{lp} | {rp}", f"duplicate of {dup}"))
            continue
        used.append((lv, rv))
    if len(used) < MIN_VIEWS:
        listed = "; ".join(f"{r.name} ({r.reason})" for r in rejected[:6])
        raise InputError(f"the board was found in both images of only {len(used)} of {len(pairs)} pairs, need at "
                         f"least {MIN_VIEWS}" + (f"; left out: {listed}" if listed else ""),
                         hint="check --board and that both cameras see the whole board")
    cal_l = calibrate_intrinsics(det_l, model=model, outliers=outliers)
    cal_r = calibrate_intrinsics(det_r, model=model, outliers=outliers)
    flags = model.flags | (cv2.CALIB_USE_INTRINSIC_GUESS if joint else cv2.CALIB_FIX_INTRINSIC)
    if same_focal:
        flags |= cv2.CALIB_SAME_FOCAL_LENGTH
    obj = board.object_points_mm()
    while True:
        out = cv2.stereoCalibrateExtended(
            [obj] * len(used), [lv.corners_uv_px.astype(np.float32) for lv, _ in used],
            [rv.corners_uv_px.astype(np.float32) for _, rv in used],
            cal_l.intrinsics.camera_matrix.copy(), cal_l.intrinsics.dist_coeffs.copy(),
            cal_r.intrinsics.camera_matrix.copy(), cal_r.intrinsics.dist_coeffs.copy(), det_l.image_size,
            np.eye(3), np.zeros(3), flags=flags, criteria=_STEREO_CRITERIA)
        rms, k1, d1, k2, d2, rot, trans, ess, fun, _rvecs, _tvecs, per_view = out
        per_view = per_view.reshape(-1, 2)
        worst = int(np.argmax(per_view.max(axis=1)))
        limit = max(outliers.factor * float(np.median(per_view)), outliers.min_error_px)
        if (not outliers.enabled or per_view[worst].max() <= limit or len(used) - 1 < MIN_VIEWS
                or len([r for r in rejected if r.reason.startswith("outlier")]) >= outliers.max_rejected_fraction * len(pairs)):
            break
        lv, rv = used.pop(worst)
        rejected.append(RejectedView(f"{lv.name} | {rv.name}",
                                     f"outlier: {per_view[worst].max():.2f} px stereo error > {limit:.2f} px"))
    left = CameraIntrinsics(k1, d1.reshape(-1), *det_l.image_size)
    right = CameraIntrinsics(k2, d2.reshape(-1), *det_r.image_size)
    rect = _rectify(left, right, rot, trans.reshape(3))
    epi = epipolar_rms_px(left, right, rect, np.concatenate([lv.corners_uv_px for lv, _ in used]),
                          np.concatenate([rv.corners_uv_px for _, rv in used]))
    return StereoResult(left, right, rot, trans.reshape(3), ess, fun, float(rms), per_view,
                        tuple((lv.name, rv.name) for lv, rv in used), tuple(rejected), rect, epi, cal_l, cal_r,
                        board, joint)
