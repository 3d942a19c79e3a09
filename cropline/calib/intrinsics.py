"""Zhang's calibration (OpenCV's ``calibrateCamera``) with per-view errors, outlier-view rejection, parameter
standard deviations and image coverage.

One bad view — a misdetected corner, a blurred frame, a board that flexed — pulls every parameter. After each
solve the worst view is dropped if its RMS reprojection error exceeds both ``factor ×`` the median view's and an
absolute floor, and the solve is repeated, until no view stands out (never below ``min_views`` views, never more
than ``max_rejected_fraction`` of them). Standard deviations come from ``calibrateCameraExtended`` (the
Gauss–Newton covariance scaled by the residual): they say how well the views pin a parameter down, not whether
the model is right — the residual plot in the report says that.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from cropline.calib.board import Board
from cropline.calib.corners import BoardView, DetectionResult, DetectorOptions, RejectedView, detect_views
from cropline.calib.images import DEFAULT_VIDEO_EVERY, count_frames, expand_inputs, iter_grey_images
from cropline.errors import InputError
from cropline.geometry.intrinsics import CameraIntrinsics

DIST_MODELS = ("k1k2", "k1k2p1p2k3", "rational")
# Zhang's method needs three views of a plane to fix all five camera-matrix terms.
MIN_VIEWS = 3
_CALIB_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
# Coverage grid: cells across the image's longer side (the other side gets as many as keep cells square).
COVERAGE_CELLS_LONG_SIDE = 8


@dataclass(frozen=True)
class ModelOptions:
    """Which camera-model terms are estimated.

    Attributes:
        dist_model: ``"k1k2"`` (radial k1, k2 and tangential p1, p2; k3 = 0), ``"k1k2p1p2k3"`` (OpenCV's
            default five terms) or ``"rational"`` (eight terms, for wide-angle lenses).
        fix_aspect: keep ``fx / fy = 1`` (``CALIB_FIX_ASPECT_RATIO``), as OpenCV's published sample result.
        zero_tangent: fix p1 = p2 = 0 (``CALIB_ZERO_TANGENT_DIST``).
        fix_principal_point: keep ``cx, cy`` at the image centre (for few, weak views).
    """

    dist_model: str = "k1k2p1p2k3"
    fix_aspect: bool = False
    zero_tangent: bool = False
    fix_principal_point: bool = False

    def __post_init__(self) -> None:
        if self.dist_model not in DIST_MODELS:
            raise InputError(f"unknown distortion model {self.dist_model!r}; expected one of "
                             f"{', '.join(DIST_MODELS)}", field="--dist-model")

    @property
    def flags(self) -> int:
        flags = 0
        if self.dist_model == "k1k2":
            flags |= cv2.CALIB_FIX_K3
        elif self.dist_model == "rational":
            flags |= cv2.CALIB_RATIONAL_MODEL
        if self.fix_aspect:
            flags |= cv2.CALIB_FIX_ASPECT_RATIO
        if self.zero_tangent:
            flags |= cv2.CALIB_ZERO_TANGENT_DIST
        if self.fix_principal_point:
            flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
        return flags

    @property
    def n_dist(self) -> int:
        return 8 if self.dist_model == "rational" else 5


@dataclass(frozen=True)
class OutlierOptions:
    """Iterative outlier-view rejection (module doc). ``enabled=False`` keeps every detected view."""

    enabled: bool = True
    factor: float = 3.0
    min_error_px: float = 0.5
    max_rejected_fraction: float = 0.25


@dataclass(frozen=True)
class IntrinsicsStd:
    """One standard deviation of each estimated parameter (0 where a parameter was held fixed)."""

    fx: float
    fy: float
    cx: float
    cy: float
    dist: np.ndarray  # shape (n,), same order as the distortion coefficients


@dataclass(frozen=True)
class Coverage:
    """Where the corners of the used views fall in the image.

    Attributes:
        counts: shape ``(cells_y, cells_x)`` int, corners per grid cell (row 0 at the image top).
        fraction: share of cells holding at least one corner, 0–1.
    """

    counts: np.ndarray
    fraction: float


@dataclass(frozen=True)
class IntrinsicsResult:
    """A finished calibration of one camera.

    Attributes:
        intrinsics: the camera matrix and distortion (OpenCV convention: pixel centres at integers).
        rms_px: RMS reprojection error over all corners of the used views.
        views: the views used, in input order.
        per_view_rms_px: shape ``(len(views),)``.
        camera_from_board: shape ``(len(views), 4, 4)``, each view's board pose (mm).
        residuals_uv_px: shape ``(len(views), rows·cols, 2)``, detected minus reprojected corner.
        rejected: views left out by detection (no board, blurred, duplicate) or as outliers, with the reason;
            outliers carry their error in ``outlier_rms_px``.
        std: parameter standard deviations.
        coverage: corner coverage of the image.
    """

    intrinsics: CameraIntrinsics
    rms_px: float
    views: tuple[BoardView, ...]
    per_view_rms_px: np.ndarray
    camera_from_board: np.ndarray
    residuals_uv_px: np.ndarray
    rejected: tuple[RejectedView, ...]
    outlier_rms_px: dict
    std: IntrinsicsStd
    coverage: Coverage
    board: Board
    model: ModelOptions
    n_candidates: int


def coverage_of(corners_uv_px: np.ndarray, image_size: tuple[int, int],
                cells_long_side: int = COVERAGE_CELLS_LONG_SIDE) -> Coverage:
    """Coverage of ``(N, 2)`` corner positions over an image of ``(width, height)`` px."""
    w, h = image_size
    cell = max(w, h) / cells_long_side
    nx, ny = max(1, round(w / cell)), max(1, round(h / cell))
    uv = corners_uv_px.reshape(-1, 2)
    ix = np.clip((uv[:, 0] / w * nx).astype(int), 0, nx - 1)
    iy = np.clip((uv[:, 1] / h * ny).astype(int), 0, ny - 1)
    counts = np.zeros((ny, nx), dtype=np.int64)
    np.add.at(counts, (iy, ix), 1)
    return Coverage(counts, float(np.mean(counts > 0)))


def _list_rejections(rejected: Sequence[RejectedView], limit: int = 8) -> str:
    parts = [f"{Path(r.name).name} ({r.reason})" for r in rejected[:limit]]
    if len(rejected) > limit:
        parts.append(f"… and {len(rejected) - limit} more")
    return "; ".join(parts)


def _solve(views: Sequence[BoardView], board: Board, size: tuple[int, int], model: ModelOptions):
    obj = [board.object_points_mm()] * len(views)
    img = [v.corners_uv_px.astype(np.float32).reshape(-1, 1, 2) for v in views]
    k0 = np.eye(3) if model.fix_aspect else None  # fx/fy of the initial matrix is what FIX_ASPECT keeps
    try:
        out = cv2.calibrateCameraExtended(obj, img, size, k0, np.zeros(model.n_dist), flags=model.flags,
                                          criteria=_CALIB_CRITERIA)
    except cv2.error as exc:
        raise InputError(f"OpenCV's calibration failed: {str(exc).strip().splitlines()[-1]}",
                         hint="the views may be too few or all nearly parallel; add tilted views") from None
    rms, k, dist, rvecs, tvecs, std_intr, _std_extr, per_view = out
    return float(rms), k, dist.reshape(-1), rvecs, tvecs, std_intr.reshape(-1), per_view.reshape(-1)


def calibrate_intrinsics(detection: DetectionResult, *, model: ModelOptions = ModelOptions(),
                         outliers: OutlierOptions = OutlierOptions()) -> IntrinsicsResult:
    """Zhang calibration of the views in ``detection`` with iterative outlier-view rejection.

    Raises :class:`InputError` listing every rejected view and why when fewer than three usable views remain.
    """
    board, size = detection.board, detection.image_size
    views = list(detection.views)
    rejected = list(detection.rejected)
    if not views:
        raise InputError(f"no {board.cols}x{board.rows} board found in any of the {detection.n_candidates} images: "
                         f"{_list_rejections(rejected)}",
                         hint="check --board (inner corners, columns x rows) and that the whole board is in view")
    if len(views) < MIN_VIEWS:
        raise InputError(f"only {len(views)} usable view(s) of {detection.n_candidates}, need at least {MIN_VIEWS}; "
                         f"left out: {_list_rejections(rejected)}",
                         hint="take 10-20 sharp views of the whole board, tilted in different directions")
    outlier_rms: dict[str, float] = {}
    max_drop = int(np.floor(outliers.max_rejected_fraction * len(views)))
    while True:
        rms, k, dist, rvecs, tvecs, std_intr, per_view = _solve(views, board, size, model)
        if not outliers.enabled or len(outlier_rms) >= max_drop or len(views) - 1 < MIN_VIEWS:
            break
        worst = int(np.argmax(per_view))
        limit = max(outliers.factor * float(np.median(per_view)), outliers.min_error_px)
        if per_view[worst] <= limit:
            break
        bad = views.pop(worst)
        outlier_rms[bad.name] = float(per_view[worst])
        rejected.append(RejectedView(bad.name, f"outlier: {per_view[worst]:.2f} px reprojection error > "
                                               f"{limit:.2f} px ({outliers.factor:g}x the median view)"))
    intr = CameraIntrinsics(k, dist, *size)
    obj = board.object_points_mm().astype(np.float64)
    poses = np.zeros((len(views), 4, 4))
    residuals = np.zeros((len(views), board.n_corners, 2))
    for i, (view, rvec, tvec) in enumerate(zip(views, rvecs, tvecs, strict=True)):
        poses[i] = np.eye(4)
        poses[i, :3, :3] = cv2.Rodrigues(rvec)[0]
        poses[i, :3, 3] = tvec.reshape(3)
        proj, _ = cv2.projectPoints(obj, rvec, tvec, k, dist)
        residuals[i] = view.corners_uv_px - proj.reshape(-1, 2)
    dist_std = np.zeros(dist.size)
    dist_std[:] = std_intr[4 : 4 + dist.size]
    fx_std, fy_std, cx_std, cy_std = map(float, std_intr[:4])
    if model.fix_aspect:  # OpenCV estimates fy and sets fx = aspect * fy; it reports fx's deviation as 0
        fx_std = fy_std * float(k[0, 0] / k[1, 1])
    std = IntrinsicsStd(fx_std, fy_std, cx_std, cy_std, dist=dist_std)
    all_corners = np.concatenate([v.corners_uv_px for v in views])
    return IntrinsicsResult(intr, rms, tuple(views), per_view.astype(np.float64), poses, residuals,
                            tuple(rejected), outlier_rms, std, coverage_of(all_corners, size), board, model,
                            detection.n_candidates)


def suggest_board(files: Sequence[Path], board: Board, *, max_images: int = 1) -> str | None:
    """When no board was found: try common and nearby inner-corner counts on the first image, for the error's hint.

    Each miss costs the classic detector ~0.1-0.2 s at 640×480, so the list is short: the common sizes, the
    counts one off (squares counted instead of inner corners), and the transposed size.
    """
    common = [(9, 6), (8, 6), (7, 5), (7, 6), (10, 7), (11, 8)]
    near = [(board.cols - 1, board.rows - 1), (board.cols + 1, board.rows + 1), (board.rows, board.cols),
            (board.cols - 1, board.rows), (board.cols, board.rows - 1)]
    candidates = [c for c in dict.fromkeys(common + near) if c != board.pattern_size and min(c) >= 2]
    for image in list(iter_grey_images(list(files)[:max_images], video_every=DEFAULT_VIDEO_EVERY))[:max_images]:
        for cols, rows in candidates:
            ok, _ = cv2.findChessboardCorners(image.image, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                              | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK)
            if ok:
                return f"a {cols}x{rows} board was found in {Path(image.name).name}: try --board {cols}x{rows}"
    return None


def calibrate_from_files(inputs: Sequence[str | Path], board: Board, *,
                         detector: DetectorOptions = DetectorOptions(), model: ModelOptions = ModelOptions(),
                         outliers: OutlierOptions = OutlierOptions(), video_every: int = DEFAULT_VIDEO_EVERY,
                         progress: bool = True) -> IntrinsicsResult:
    """Images, folders or videos → a calibration: detect, filter, solve (what ``cropline calibrate intrinsics`` runs)."""
    files = expand_inputs(inputs)
    detection = detect_views(iter_grey_images(files, video_every=video_every), board, detector,
                             total=count_frames(files, video_every=video_every), progress=progress)
    if not detection.views:
        hint = suggest_board(files, board) or "check --board (inner corners, columns x rows) and the images"
        where = str(files[0].parent) if len({f.parent for f in files}) == 1 else f"{len(files)} inputs"
        raise InputError(f"no {board.cols}x{board.rows} board found in any of the {detection.n_candidates} images "
                         f"({_list_rejections(detection.rejected, limit=4)})", path=where, hint=hint)
    return calibrate_intrinsics(detection, model=model, outliers=outliers)
