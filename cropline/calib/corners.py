"""Checkerboard corners: detection (OpenCV's classic and sector-based detectors), sub-pixel refinement, one
canonical corner order, and the rejection of blurred and duplicate views.

Sub-pixel window. ``cv2.cornerSubPix`` is most accurate with the largest window that does not reach the
neighbouring corners: on synthetic boards (``cropline.calib.synthetic``, 16 views, blur 0.7–1.5 px) the error
fell from ~0.1 px at half-window 3 to ~0.03 px at 11, but jumped to several pixels once the half-window passed
0.6–0.8 of the smallest corner spacing in the view. The half-window is therefore chosen per view as
``subpix_window_fraction`` (0.4) of that spacing, capped at ``subpix_window_max_px`` (11, the value OpenCV's
calibration sample uses). Termination: 30 iterations or a step below 0.1 px, also the sample's (a tighter
``eps`` changed the synthetic error by < 0.005 px).

Canonical order (see :mod:`cropline.calib.board` for the board frame): a printed board is only ever seen from its
front, so the grid's ``X × Y`` must turn the same way in the image as on the paper — a detection that turns the
other way is mirrored and its columns are reversed. For a board with ``cols + rows`` odd a half turn swaps every
square's colour, so the order whose inner squares match the expected black/white pattern is the right one.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import cv2
import numpy as np
from tqdm import tqdm

from cropline.calib.board import Board
from cropline.calib.images import GreyImage
from cropline.errors import InputError

METHODS = ("auto", "classic", "sb")
_CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
# No CALIB_CB_EXHAUSTIVE: it found no extra board in our tests and makes each miss ~1.6x slower (0.7 s at 640x480).
_SB_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
# The classic detector happily returns an 8x6 patch of a 9x6 board (a --board one too small), which would be
# calibrated with the wrong corner identities. The first views found are therefore also searched for a board one
# corner wider and one taller; one search costs ~0.1-0.2 s, so only this many views are checked (one board is
# used for a whole session).
LARGER_BOARD_CHECK_VIEWS = 3


@dataclass(frozen=True)
class DetectorOptions:
    """How corners are found and which views are kept.

    Attributes:
        method: ``"classic"`` (``findChessboardCorners`` + ``cornerSubPix``), ``"sb"`` (the sector-based
            ``findChessboardCornersSB``, more robust to blur and noise, with its own sub-pixel fit, then
            ``cornerSubPix``) or ``"auto"`` (classic, and SB where classic finds nothing).
        subpix_window_fraction, subpix_window_min_px, subpix_window_max_px: the per-view half-window (module doc).
        subpix_half_window_px: a fixed half-window instead (11 reproduces OpenCV's calibration sample).
        subpix_eps_px, subpix_max_iter: ``cornerSubPix`` termination.
        max_edge_width_px: reject a view whose mean black/white edge width (``cv2.estimateChessboardSharpness``)
            exceeds this — motion blur or defocus. Sharp 640×480 prints measure 2.5–3.5 px; a Gaussian blur of
            sigma 2 px makes them ~6 px.
        duplicate_fraction: reject a view whose corners lie within this fraction of the image diagonal (mean
            distance) of an already kept view: a second copy of a view adds weight, not information.
        detect_max_side_px: find corners on a copy scaled down to this size (the classic detector slows with
            area); they are refined at full resolution.
    """

    method: str = "auto"
    subpix_window_fraction: float = 0.4
    subpix_window_min_px: int = 2
    subpix_window_max_px: int = 11
    subpix_half_window_px: int | None = None
    subpix_eps_px: float = 0.1
    subpix_max_iter: int = 30
    max_edge_width_px: float = 5.0
    duplicate_fraction: float = 0.01
    detect_max_side_px: int = 1280

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(f"unknown corner detector {self.method!r}; expected one of {', '.join(METHODS)}",
                             field="--detector")
        if self.subpix_half_window_px is not None and self.subpix_half_window_px < 1:
            raise InputError(f"must be at least 1 px, got {self.subpix_half_window_px}", field="--subpix-window")


@dataclass(frozen=True)
class BoardView:
    """A view in which the whole board was found.

    Attributes:
        name: the image (``path`` or ``path#frameNNNNN``).
        corners_uv_px: shape ``(rows·cols, 2)`` float64, sub-pixel inner corners in canonical order.
        method: which detector found them (``"classic"`` or ``"sb"``).
        edge_width_px: mean edge width (blur measure), pixels.
        subpix_half_window_px: the ``cornerSubPix`` half-window used.
    """

    name: str
    corners_uv_px: np.ndarray
    method: str
    edge_width_px: float
    subpix_half_window_px: int


@dataclass(frozen=True)
class RejectedView:
    """A candidate view left out, and why (``"no 9x6 board found"``, ``"blurred: …"``, ``"duplicate of …"``)."""

    name: str
    reason: str


@dataclass(frozen=True)
class DetectionResult:
    """All views of one camera: those kept, those rejected (in input order) and the common image size."""

    views: tuple[BoardView, ...]
    rejected: tuple[RejectedView, ...]
    image_size: tuple[int, int]
    board: Board
    extra: dict = field(default_factory=dict)

    @property
    def n_candidates(self) -> int:
        return len(self.views) + len(self.rejected)


def min_corner_spacing_px(corners_uv_px: np.ndarray, board: Board) -> float:
    """Smallest distance between grid neighbours, px (corners ``(rows·cols, 2)`` in grid order)."""
    g = corners_uv_px.reshape(board.rows, board.cols, 2)
    along_x = np.linalg.norm(np.diff(g, axis=1), axis=2)
    along_y = np.linalg.norm(np.diff(g, axis=0), axis=2)
    return float(min(along_x.min(), along_y.min()))


def _find_raw(grey: np.ndarray, board: Board, method: str, max_side_px: int) -> np.ndarray | None:
    """Whole-pixel corners ``(N, 2)`` in the detector's order, or None."""
    scale = min(1.0, max_side_px / max(grey.shape))
    small = grey if scale == 1.0 else cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    if method == "classic":
        ok, corners = cv2.findChessboardCorners(small, board.pattern_size, flags=_CLASSIC_FLAGS)
    else:
        ok, corners = cv2.findChessboardCornersSB(small, board.pattern_size, flags=_SB_FLAGS)
    if not ok or corners is None or len(corners) != board.n_corners:
        return None
    pts = corners.reshape(-1, 2).astype(np.float64)
    if scale != 1.0:  # pixel centres sit at integers: scale about the -0.5 pixel edge
        pts = (pts + 0.5) / scale - 0.5
    return pts


def refine_subpix(grey: np.ndarray, corners_uv_px: np.ndarray, board: Board, options: DetectorOptions
                  ) -> tuple[np.ndarray, int]:
    """``cornerSubPix`` with the per-view half-window; returns the refined ``(N, 2)`` corners and the half-window."""
    if options.subpix_half_window_px is not None:
        half = int(options.subpix_half_window_px)
    else:
        spacing = min_corner_spacing_px(corners_uv_px, board)
        half = int(np.clip(np.floor(options.subpix_window_fraction * spacing), options.subpix_window_min_px,
                           options.subpix_window_max_px))
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, options.subpix_max_iter, options.subpix_eps_px)
    pts = corners_uv_px.reshape(-1, 1, 2).astype(np.float32)
    refined = cv2.cornerSubPix(grey, pts, (half, half), (-1, -1), criteria)
    return refined.reshape(-1, 2).astype(np.float64), half


def _sample(grey: np.ndarray, uv_px: np.ndarray) -> np.ndarray:
    """Bilinear grey values at ``(N, 2)`` pixel positions."""
    map_xy = uv_px.reshape(1, -1, 2).astype(np.float32)
    return cv2.remap(grey, map_xy, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1).astype(float)


def canonical_order(corners_uv_px: np.ndarray, grey: np.ndarray, board: Board) -> np.ndarray:
    """Reorder detected corners ``(rows·cols, 2)`` into the board's canonical order (module doc)."""
    g = corners_uv_px.reshape(board.rows, board.cols, 2)
    x_dir = g[0, -1] - g[0, 0]
    y_dir = g[-1, 0] - g[0, 0]
    if x_dir[0] * y_dir[1] - x_dir[1] * y_dir[0] < 0:  # seen mirrored: not the printed side's handedness
        g = g[:, ::-1]
    if board.orientation_unique:
        centres = 0.25 * (g[:-1, :-1] + g[1:, :-1] + g[:-1, 1:] + g[1:, 1:])  # inner squares, (rows-1, cols-1, 2)
        jj, ii = np.mgrid[0 : board.rows - 1, 0 : board.cols - 1]
        black = board.is_black(ii + 0.5, jj + 0.5)
        grey_at = _sample(grey, centres.reshape(-1, 2)).reshape(black.shape)
        if grey_at[black].mean() > grey_at[~black].mean():  # colours swapped: the half turn
            g = g[::-1, ::-1]
    else:
        flipped = g[::-1, ::-1]
        if flipped[0, 0].sum() < g[0, 0].sum():  # symmetric board: origin nearest the image's top-left
            g = flipped
    return np.ascontiguousarray(g.reshape(-1, 2))


def edge_width_px(grey: np.ndarray, corners_uv_px: np.ndarray, board: Board) -> float:
    """Mean black/white edge width of the board in the image (``cv2.estimateChessboardSharpness``), px."""
    pts = corners_uv_px.reshape(-1, 1, 2).astype(np.float32)
    try:
        stats = cv2.estimateChessboardSharpness(grey, board.pattern_size, pts)
    except cv2.error:
        return float("nan")
    return float(stats[0][0])


def _detect(grey: np.ndarray, board: Board, options: DetectorOptions) -> tuple[BoardView | None, str]:
    methods = ("classic", "sb") if options.method == "auto" else (options.method,)
    reason = f"no {board.cols}x{board.rows} board found"
    for method in methods:
        raw = _find_raw(grey, board, method, options.detect_max_side_px)
        if raw is None:
            continue
        refined, half = refine_subpix(grey, raw, board, options)
        ordered = canonical_order(refined, grey, board)
        return BoardView("", ordered, method, edge_width_px(grey, ordered, board), half), ""
    return None, reason


def detect_board(grey: np.ndarray, board: Board, options: DetectorOptions = DetectorOptions()
                 ) -> BoardView | None:
    """Find the whole board in one grey image ``(H, W)`` uint8; None when it is not (entirely) there."""
    return _detect(grey, board, options)[0]


def larger_board_in(grey: np.ndarray, board: Board, corners_uv_px: np.ndarray,
                    max_side_px: int = 1280) -> tuple[int, int] | None:
    """``(cols, rows)`` of a board one corner wider or taller than ``board`` around its detected corners, else None.

    Only a crop around the detection (its box grown by 2.5 corner spacings, room for one more row of squares and
    the border) is searched: a failing search of the whole image can take over a second.
    """
    spacing = float(np.max(np.linalg.norm(np.diff(corners_uv_px.reshape(board.rows, board.cols, 2), axis=1), axis=2)))
    lo = np.floor(corners_uv_px.min(axis=0) - 2.5 * spacing).astype(int)
    hi = np.ceil(corners_uv_px.max(axis=0) + 2.5 * spacing).astype(int)
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    crop = grey[y0 : min(hi[1], grey.shape[0]), x0 : min(hi[0], grey.shape[1])]
    for cols, rows in ((board.cols + 1, board.rows), (board.cols, board.rows + 1)):
        if _find_raw(crop, Board(cols, rows), "classic", max_side_px) is not None:
            return (cols, rows)
    return None


def _duplicate_of(corners_uv_px: np.ndarray, kept: list[BoardView], limit_px: float) -> str | None:
    for view in kept:
        if float(np.mean(np.linalg.norm(view.corners_uv_px - corners_uv_px, axis=1))) < limit_px:
            return view.name
    return None


def detect_views(images: Iterable[GreyImage], board: Board, options: DetectorOptions = DetectorOptions(), *,
                 total: int | None = None, progress: bool = True, desc: str = "corners") -> DetectionResult:
    """Detect the board in every image, with a progress bar; filter blurred and duplicate views.

    Raises :class:`InputError` naming both files when an image's size differs from the first one's (one
    calibration is for one resolution). Images where no board is found are rejected, not errors: the caller
    decides whether enough views are left.
    """
    views: list[BoardView] = []
    rejected: list[RejectedView] = []
    size: tuple[int, int] | None = None
    first_name = ""
    n_found = 0
    for item in tqdm(images, total=total, desc=desc, unit="img", disable=not progress, leave=False):
        if size is None:
            size, first_name = item.size, item.name
        elif item.size != size:
            raise InputError(f"is {item.size[0]}x{item.size[1]} but {first_name} is {size[0]}x{size[1]}",
                             path=item.name, hint="calibrate one camera resolution at a time")
        found, why = _detect(item.image, board, options)
        if found is None:
            rejected.append(RejectedView(item.name, why))
            continue
        if n_found < LARGER_BOARD_CHECK_VIEWS:
            n_found += 1
            larger = larger_board_in(item.image, board, found.corners_uv_px, options.detect_max_side_px)
            if larger is not None:
                raise InputError(f"holds a {larger[0]}x{larger[1]} board, more inner corners than --board "
                                 f"{board.cols}x{board.rows}: only part of it was matched", path=item.name,
                                 field="--board", hint=f"count the inner corners; try --board {larger[0]}x{larger[1]}"
                                                       " or larger")
        if found.edge_width_px > options.max_edge_width_px:
            rejected.append(RejectedView(item.name, f"blurred: edge width {found.edge_width_px:.1f} px > "
                                                    f"{options.max_edge_width_px:g} px"))
            continue
        dup = _duplicate_of(found.corners_uv_px, views, options.duplicate_fraction * float(np.hypot(*size)))
        if dup is not None:
            rejected.append(RejectedView(item.name, f"duplicate of {dup}"))
            continue
        views.append(BoardView(item.name, found.corners_uv_px, found.method, found.edge_width_px,
                               found.subpix_half_window_px))
    if size is None:
        raise InputError("no images to calibrate from")
    return DetectionResult(tuple(views), tuple(rejected), size, board)
