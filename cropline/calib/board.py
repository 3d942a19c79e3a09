"""The calibration target: a checkerboard's inner-corner grid, its square size and its colour layout.

Board frame (``xyz_board_mm``, OpenCV's convention): origin at the inner corner next to a **black** outer corner
square, ``X`` along the board's ``cols`` inner corners, ``Y`` along its ``rows``, ``Z = X × Y`` pointing *into* the
board (away from a camera that sees its printed side). Corner ``i`` is ``(i % cols, i // cols) · square_mm``:
row-major, as OpenCV's detectors return them.

A board with ``cols + rows`` odd (9×6, 7×6, …) has black outer squares on one short side only, so its origin is
unique up to nothing: detections can be put in one canonical order (see :mod:`cropline.calib.corners`) and the
same physical corner gets the same index in every view — which stereo and the ground-board mount need. A board
with ``cols + rows`` even is symmetric under a half turn; its order is then fixed by the image (origin nearest the
image's top-left), which is good for intrinsics and for a roughly parallel stereo pair only.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from cropline.errors import InputError

_LENGTH_UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}


@dataclass(frozen=True)
class Board:
    """A checkerboard by its inner corners.

    Attributes:
        cols: inner corners along the board's ``X`` (OpenCV's pattern width), at least 2.
        rows: inner corners along ``Y`` (pattern height), at least 2.
        square_mm: side of one square in millimetres (any positive unit works if used consistently;
            ``square_mm = 1`` gives results in board squares).
    """

    cols: int
    rows: int
    square_mm: float = 1.0

    def __post_init__(self) -> None:
        if int(self.cols) < 2 or int(self.rows) < 2:
            raise ValueError(f"a board needs at least 2x2 inner corners, got {self.cols}x{self.rows}")
        if not float(self.square_mm) > 0:
            raise ValueError(f"square_mm must be positive, got {self.square_mm}")
        object.__setattr__(self, "cols", int(self.cols))
        object.__setattr__(self, "rows", int(self.rows))
        object.__setattr__(self, "square_mm", float(self.square_mm))

    @property
    def pattern_size(self) -> tuple[int, int]:
        """``(cols, rows)``, the ``patternSize`` OpenCV's detectors take."""
        return (self.cols, self.rows)

    @property
    def n_corners(self) -> int:
        return self.cols * self.rows

    @property
    def orientation_unique(self) -> bool:
        """True when the colour layout fixes the origin (one even and one odd inner-corner count)."""
        return (self.cols + self.rows) % 2 == 1

    @property
    def size_mm(self) -> tuple[float, float]:
        """Extent of the inner-corner grid ``(X, Y)`` in mm."""
        return ((self.cols - 1) * self.square_mm, (self.rows - 1) * self.square_mm)

    def object_points_mm(self) -> np.ndarray:
        """Inner corners in the board frame, shape ``(rows·cols, 3)`` float32, mm, row-major, ``Z = 0``."""
        grid = np.mgrid[0 : self.cols, 0 : self.rows].T.reshape(-1, 2)
        pts = np.zeros((self.n_corners, 3), np.float32)
        pts[:, :2] = grid * self.square_mm
        return pts

    def is_black(self, sx: np.ndarray, sy: np.ndarray) -> np.ndarray:
        """Colour of the squares containing board points ``(sx, sy)`` given **in squares** (not mm).

        The square between inner corners ``(i-1, j-1)`` and ``(i, j)`` — i.e. ``floor(s) = (i-1, j-1)`` — is black
        when ``i + j`` is even, so the outer square at the origin, ``floor = (-1, -1)``, is black.
        """
        return (np.floor(sx).astype(np.int64) + np.floor(sy).astype(np.int64)) % 2 == 0


def parse_board(text: str, *, square_mm: float = 1.0) -> Board:
    """``"9x6"`` (inner corners, columns × rows) → :class:`Board`; a clear error otherwise."""
    found = re.fullmatch(r"\s*(\d+)\s*[xX×*]\s*(\d+)\s*", str(text))
    if not found:
        raise InputError(f"expected inner corners as COLSxROWS like 9x6, got {text!r}", field="--board")
    cols, rows = int(found.group(1)), int(found.group(2))
    if cols < 3 or rows < 3 or cols > 100 or rows > 100:
        # OpenCV's corner finders need more than 2 corners each way
        raise InputError(f"a board needs 3x3 to 100x100 inner corners, got {cols}x{rows}", field="--board",
                         hint="count the inner corners where four squares meet, not the squares")
    return Board(cols, rows, square_mm)


def parse_length_mm(text: str | float) -> float:
    """``"25mm"``, ``"2.5cm"``, ``"0.025m"``, ``"1in"`` or a bare number (mm) → millimetres."""
    if isinstance(text, int | float):
        value, unit = float(text), "mm"
    else:
        found = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?\d+)?)\s*(mm|cm|m|in)?\s*", text)
        if not found:
            raise InputError(f"expected a length like 25mm, 2.5cm or 0.025m, got {text!r}", field="--square")
        value, unit = float(found.group(1)), found.group(2) or "mm"
    mm = value * _LENGTH_UNITS_MM[unit]
    if not 0 < mm < 1e5:
        raise InputError(f"must be positive, got {text!r}", field="--square")
    return mm
