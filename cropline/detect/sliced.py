"""Sliced inference: cut an image much larger than the training images into tiles of their size, detect per
tile, stitch the boxes back (the dataset tools' stitch, :func:`cropline.datasets.stitch.stitch_detections`).

A detector trained on ~500 px drone tiles and given a whole 2000 × 500 px plot shrinks the plot to its input size:
seedlings become a few pixels and most are missed (14 boxes on a plot of 53–102 plants). Cutting the plot the
way the training tiles were cut keeps the plants at the scale the model learned. ``mode``:

* ``"auto"`` (default): slice only when the image is more than ``auto_factor`` × the tile size along an axis;
* ``"on"``: always slice (one tile when the image is no larger than a tile);
* ``"off"``: never.

The grid has ``round(W / tile_w)`` × ``round(H / tile_h)`` tiles (at least 1), neighbours overlapping by
``overlap_fraction`` of a tile, so each tile is close to the training size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from cropline.datasets.stitch import StitchParams, stitch_detections
from cropline.datasets.tiling import TileGrid, TileWindows
from cropline.detect.base import Detections, Detector

SliceMode = Literal["auto", "on", "off"]


@dataclass
class SlicedDetector:
    """Wrap ``detector`` (see the module docstring); a :class:`~cropline.detect.base.Detector` itself."""

    detector: Detector
    tile_wh_px: tuple[int, int]
    mode: SliceMode = "auto"
    overlap_fraction: float = 0.15
    auto_factor: float = 1.5
    stitch: StitchParams = StitchParams()
    last_tiles: int = 1  # tiles used for the last image (for reports)

    @property
    def names(self) -> tuple[str, ...]:
        return self.detector.names

    def grid(self, image_wh_px: tuple[int, int]) -> TileWindows | None:
        """The tiles for an image of this size, or ``None`` when it is detected whole."""
        w, h = image_wh_px
        tw, th = self.tile_wh_px
        if self.mode == "off" or (self.mode == "auto" and w <= self.auto_factor * tw and h <= self.auto_factor * th):
            return None
        cols, rows = max(1, round(w / tw)), max(1, round(h / th))
        if rows == cols == 1:
            return None
        return TileGrid(rows=rows, cols=cols, overlap_fraction=self.overlap_fraction).windows((w, h))

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        windows = self.grid((image_bgr.shape[1], image_bgr.shape[0]))
        if windows is None:
            self.last_tiles = 1
            return self.detector(image_bgr)
        parts = []
        for x, y, w, h in windows.xywh_px.tolist():
            parts.append(self.detector(np.ascontiguousarray(image_bgr[y:y + h, x:x + w])))
        self.last_tiles = len(parts)
        return stitch_detections(parts, windows, self.stitch)
