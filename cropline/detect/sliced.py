"""Sliced inference: cut an image much larger than the training images into tiles of their size, detect per
tile, stitch the boxes back (the dataset tools' stitch, :func:`cropline.datasets.stitch.stitch_detections`).

A detector trained on ~500 px drone tiles and given a whole 2000 × 500 px plot shrinks the plot to its input size:
seedlings become a few pixels and most are missed (14 boxes on a plot of 53–102 plants). Cutting the plot the
way the training tiles were cut keeps the plants at the scale the model learned. ``mode``:

* ``"auto"`` (default): slice only when the image is more than ``auto_factor`` × the tile size along an axis,
  and never for a model trained on whole camera frames (a forward-view model: its dataset's ``image_kind:
  frames``, recorded in the checkpoint), which sees a larger frame resized, as in training;
* ``"on"``: always slice (one tile when the image is no larger than a tile);
* ``"off"``: never.

The grid has ``round(W / tile_w)`` × ``round(H / tile_h)`` tiles (at least 1), neighbours overlapping by
``overlap_fraction`` of a tile, so each tile is close to the training size.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from cropline.datasets.stitch import StitchParams, stitch_detections
from cropline.datasets.tiling import TileGrid, TileWindows
from cropline.detect.base import Detections, Detector
from cropline.errors import InputError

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


def slicing_tile_px(weights: str | Path, mode: SliceMode, slice_px: tuple[int, int] | None = None
                    ) -> tuple[int, int] | None:
    """The tile size ``predict``/``val`` slice with for these weights, or ``None`` to detect images whole.

    ``"off"``: ``None``. ``"on"``: ``slice_px``, else the checkpoint's training image size (an
    :class:`~cropline.errors.InputError` when it records none). ``"auto"``: ``None`` for a checkpoint trained
    on whole frames (``image_kind: frames``) unless ``slice_px`` is given, else as ``"on"`` (``None`` when the
    size is not recorded); :meth:`SlicedDetector.grid` then slices only images much larger than the tile.
    """
    if mode == "off":
        return None
    if slice_px is not None:
        return int(slice_px[0]), int(slice_px[1])
    from cropline.models.checkpoint import training_image_kind, training_image_wh

    if mode == "auto" and training_image_kind(weights) == "frames":
        return None
    tile = training_image_wh(weights)
    if tile is None and mode == "on":
        raise InputError("--slice on: this checkpoint does not record its training image size", path=Path(weights),
                         field="--slice", hint="give --slice-px WxH")
    return tile
