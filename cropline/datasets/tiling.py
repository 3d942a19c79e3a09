"""Cutting an image and its boxes into a rows × cols grid of tiles, and naming the tiles.

The paper cut each drone photo into 3 × 3 tiles. Without overlap the tiles partition the image exactly: along
an axis of length ``L`` cut ``n`` ways the borders are at ``round(i·L/n)``, so every pixel (and every point
label) lies in exactly one tile, and tile sizes differ by at most one pixel when ``n`` does not divide ``L``.
With overlap all tiles have the same size, ``ceil((L + (n − 1)·overlap) / n)``, spread evenly from edge to
edge, so neighbours overlap by ``overlap`` pixels (up to one more when the division is not exact). A box is clipped to each tile it touches and kept there when the visible part is
at least ``min_visible`` of the box's area. Without overlap a box is cut into at most four pieces whose
fractions add up to 1, so ``min_visible ≤ 0.25`` guarantees that every box is kept in at least one tile.

Tile names trace back to the source and the grid cell: ``<source stem>__r<row>c<col><suffix>``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from cropline.datasets.boxes import ImageBoxes
from cropline.errors import ConfigError

TILE_NAME_SEPARATOR = "__"
_TILE_NAME = re.compile(r"^(?P<stem>.+)__r(?P<row>\d+)c(?P<col>\d+)$")


@dataclass(frozen=True)
class TileGrid:
    """How to cut images into tiles.

    Attributes:
        rows, cols: grid size (the paper: 3 × 3).
        overlap_px: overlap between neighbouring tiles, pixels; exclusive with ``overlap_fraction``.
        overlap_fraction: overlap as a fraction of the tile size, in ``[0, 1)``.
        min_visible: keep a clipped box in a tile when at least this fraction of its area is inside, ``(0, 1]``.
    """

    rows: int = 3
    cols: int = 3
    overlap_px: int = 0
    overlap_fraction: float = 0.0
    min_visible: float = 0.25

    def __post_init__(self) -> None:
        if self.rows < 1 or self.cols < 1:
            raise ConfigError(f"grid must be at least 1×1, got {self.rows}×{self.cols}", field="grid")
        if self.overlap_px < 0:
            raise ConfigError(f"must be ≥ 0, got {self.overlap_px}", field="overlap_px")
        if not 0.0 <= self.overlap_fraction < 1.0:
            raise ConfigError(f"must be in [0, 1), got {self.overlap_fraction}", field="overlap_fraction")
        if self.overlap_px and self.overlap_fraction:
            raise ConfigError("give overlap in px or as a fraction, not both", field="overlap")
        if not 0.0 < self.min_visible <= 1.0:
            raise ConfigError(f"must be in (0, 1], got {self.min_visible}", field="min_visible")

    def windows(self, image_wh_px: tuple[int, int]) -> TileWindows:
        """The tile rectangles of an image of ``(width, height)`` pixels, row-major."""
        width, height = image_wh_px
        xs, tile_w = _axis(width, self.cols, self.overlap_px, self.overlap_fraction)
        ys, tile_h = _axis(height, self.rows, self.overlap_px, self.overlap_fraction)
        row, col = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        row, col = row.ravel(), col.ravel()
        xywh = np.column_stack((xs[col], ys[row], tile_w[col], tile_h[row]))
        return TileWindows(xywh.astype(np.int64), row.astype(np.int64), col.astype(np.int64), (width, height))


def _axis(length: int, n: int, overlap_px: int, overlap_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Tile starts and sizes along one axis, both ``(n,)`` int64 (module docstring for the rule)."""
    if n > length:
        raise ConfigError(f"an axis of {length} px cannot be cut {n} ways", field="grid")
    if overlap_fraction:
        overlap_px = math.ceil(overlap_fraction * length / (n - (n - 1) * overlap_fraction))
    if overlap_px == 0:
        edges = np.floor(np.arange(n + 1) * length / n + 0.5).astype(np.int64)
        return edges[:-1], np.diff(edges)
    size = math.ceil((length + (n - 1) * overlap_px) / n)
    if n > 1 and (overlap_px >= size or size > length):
        # each tile would be the whole image (or more): the grid would silently become n copies of the image
        raise ConfigError(f"an overlap of {overlap_px} px leaves no {n}-way grid on a {length} px axis "
                          f"(the largest overlap is {max(length // (n - 1) - 1, 0) if n > 1 else 0} px)",
                          field="overlap_px")
    size = min(length, size)
    starts = np.floor(np.arange(n) * (length - size) / max(n - 1, 1) + 0.5).astype(np.int64)
    return starts, np.full(n, size, dtype=np.int64)


@dataclass(frozen=True)
class TileWindows:
    """The tiles of one image.

    Attributes:
        xywh_px: shape ``(T, 4)`` int64, ``(x0, y0, width, height)`` of each tile in source pixels.
        row, col: shape ``(T,)`` int64 grid cell of each tile.
        image_wh_px: ``(width, height)`` of the source image.
    """

    xywh_px: np.ndarray
    row: np.ndarray
    col: np.ndarray
    image_wh_px: tuple[int, int]

    def __len__(self) -> int:
        return len(self.xywh_px)

    @property
    def xyxy_px(self) -> np.ndarray:
        """Tile rectangles as corners, ``(T, 4)`` float64, source pixels."""
        xywh = self.xywh_px.astype(np.float64)
        return np.column_stack((xywh[:, :2], xywh[:, :2] + xywh[:, 2:]))

    def crop(self, image: np.ndarray, index: int) -> np.ndarray:
        """Tile ``index`` of ``image`` (shape ``(H, W, ...)``), a view."""
        x0, y0, w, h = (int(v) for v in self.xywh_px[index])
        return image[y0:y0 + h, x0:x0 + w]


@dataclass(frozen=True)
class TileBoxes:
    """The boxes of one tile.

    Attributes:
        boxes: clipped boxes in *tile* pixels (origin at the tile's top-left corner).
        source_index: shape ``(K,)`` int64, which source box each came from.
        visible_fraction: shape ``(K,)`` float64 in ``(0, 1]``, clipped area / source box area.
    """

    boxes: ImageBoxes
    source_index: np.ndarray
    visible_fraction: np.ndarray


def boxes_in_tile(boxes: ImageBoxes, windows: TileWindows, index: int, min_visible: float) -> TileBoxes:
    """Clip source boxes to tile ``index`` and keep those with at least ``min_visible`` of their area inside."""
    x0, y0, w, h = (float(v) for v in windows.xywh_px[index])
    xyxy = boxes.xyxy_px
    clipped = np.column_stack((np.clip(xyxy[:, 0], x0, x0 + w), np.clip(xyxy[:, 1], y0, y0 + h),
                               np.clip(xyxy[:, 2], x0, x0 + w), np.clip(xyxy[:, 3], y0, y0 + h)))
    area = boxes.area_px2
    clipped_area = (clipped[:, 2] - clipped[:, 0]) * (clipped[:, 3] - clipped[:, 1])
    fraction = np.divide(clipped_area, area, out=np.zeros_like(area), where=area > 0)
    keep = (clipped_area > 0) & (fraction >= min_visible)
    shifted = clipped[keep] - np.array([x0, y0, x0, y0])
    tile = ImageBoxes(shifted, boxes.class_id[keep], (int(w), int(h)))
    return TileBoxes(tile, np.nonzero(keep)[0].astype(np.int64), fraction[keep])


def points_in_tile(uv_px: np.ndarray, windows: TileWindows, index: int) -> np.ndarray:
    """Points inside tile ``index`` (half-open window), in tile pixels; shape ``(K, 2)``."""
    x0, y0, w, h = (float(v) for v in windows.xywh_px[index])
    uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
    inside = (uv[:, 0] >= x0) & (uv[:, 0] < x0 + w) & (uv[:, 1] >= y0) & (uv[:, 1] < y0 + h)
    return uv[inside] - np.array([x0, y0])


def tile_name(source_stem: str, row: int, col: int, suffix: str = "") -> str:
    """``500001`` , row 0, col 2 → ``500001__r0c2`` (+ suffix)."""
    return f"{source_stem}{TILE_NAME_SEPARATOR}r{row}c{col}{suffix}"


def parse_tile_name(stem: str) -> tuple[str, int, int] | None:
    """``"500001__r0c2"`` → ``("500001", 0, 2)``; ``None`` when the name is not a tile name."""
    match = _TILE_NAME.match(stem)
    if match is None:
        return None
    return match["stem"], int(match["row"]), int(match["col"])
