"""The YOLOv5 detection head, written to export cleanly (static shapes, no in-place slice writes).

Per level ``i`` (strides 8, 16, 32) a 1×1 conv predicts ``na · (5 + nc)`` channels: for each anchor the box
``(tx, ty, tw, th)``, objectness and ``nc`` class logits. Decoding (YOLOv5 v6)::

    xy_px = (2·σ(txy) − 0.5 + grid_cell) · stride
    wh_px = (2·σ(twh))² · anchor_px

Modes:
    * training: a list of raw logits per level, each ``(B, na, ny, nx, 5 + nc)`` (what the loss needs);
    * eval: **one tensor** ``(B, N, 5 + nc)`` with ``N = na · Σ ny·nx``: ``cx, cy, w, h`` in *input* pixels,
      then objectness and the ``nc`` class probabilities (all sigmoid). NMS is outside the graph
      (:mod:`cropline.detect.nms`).

Export: the grids are built once, at init, for ``img_size`` (non-persistent buffers, so a checkpoint loads at any
size), decoded with ``split`` + ``cat`` instead of slice assignment (which becomes ONNX ScatterND). An input of
another size rebuilds its grid on the fly in plain Python, so eager use at any multiple of 32 still works.
"""

from __future__ import annotations

import math

import torch
from torch import nn

#: YOLOv5's COCO anchors in input pixels, (w, h) per anchor, for P3/8, P4/16, P5/32.
DEFAULT_ANCHORS_PX: tuple[tuple[tuple[float, float], ...], ...] = (
    ((10, 13), (16, 30), (33, 23)),
    ((30, 61), (62, 45), (59, 119)),
    ((116, 90), (156, 198), (373, 326)),
)
DEFAULT_STRIDES: tuple[int, ...] = (8, 16, 32)


def make_grid(ny: int, nx: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Cell indices, shape ``(ny, nx, 2)`` as ``(x, y)`` (3-D, so ``channels_last`` conversion leaves it alone)."""
    ys, xs = torch.meshgrid(torch.arange(ny, dtype=dtype), torch.arange(nx, dtype=dtype), indexing="ij")
    return torch.stack((xs, ys), dim=-1)


class Detect(nn.Module):
    """YOLOv5 head over feature maps with ``channels`` (one per level); see the module docstring for outputs."""

    def __init__(self, num_classes: int, channels: tuple[int, ...],
                 anchors_px: tuple[tuple[tuple[float, float], ...], ...] = DEFAULT_ANCHORS_PX,
                 strides: tuple[int, ...] = DEFAULT_STRIDES, img_size: int = 640) -> None:
        super().__init__()
        if not (len(channels) == len(anchors_px) == len(strides)):
            raise ValueError(f"Detect: {len(channels)} levels of channels, {len(anchors_px)} of anchors, "
                             f"{len(strides)} strides; expected the same number")
        self.num_classes = num_classes
        self.num_outputs = num_classes + 5
        self.num_levels = len(channels)
        self.num_anchors = len(anchors_px[0])
        self.strides = tuple(int(s) for s in strides)
        self.img_size = int(img_size)
        #: (levels, anchors, 2) anchor (w, h) in input pixels; persistent, so a checkpoint carries its anchors.
        self.register_buffer("anchors_px", torch.tensor(anchors_px, dtype=torch.float32))
        self.m = nn.ModuleList(nn.Conv2d(c, self.num_anchors * self.num_outputs, 1) for c in channels)
        for i, s in enumerate(self.strides):
            n = math.ceil(self.img_size / s)
            self.register_buffer(f"grid_{i}", make_grid(n, n), persistent=False)

    def init_biases(self, class_frequency: torch.Tensor | None = None) -> None:
        """YOLOv5's prior: about 8 objects per 640² image for objectness, ``0.6 / nc`` for each class."""
        for conv, s in zip(self.m, self.strides, strict=True):
            b = conv.bias.detach().view(self.num_anchors, self.num_outputs)
            b[:, 4] = math.log(8 / (640 / s) ** 2)
            if class_frequency is None:
                b[:, 5:] = math.log(0.6 / (self.num_classes - 0.99))
            else:
                b[:, 5:] = torch.log(class_frequency / class_frequency.sum())
            conv.bias = nn.Parameter(b.reshape(-1))

    def _grid(self, level: int, ny: int, nx: int, like: torch.Tensor) -> torch.Tensor:
        grid = getattr(self, f"grid_{level}")
        if grid.shape[0] != ny or grid.shape[1] != nx:  # another input size (a rect letterbox): eager use only
            key = (level, ny, nx, like.dtype, like.device)
            cache = self.__dict__.setdefault("_other_grids", {})  # plain dict: not state, not traced
            if key not in cache:
                if len(cache) > 32:
                    cache.clear()
                cache[key] = make_grid(ny, nx, like.dtype).to(like.device)
            grid = cache[key]
        return grid.to(like.dtype).view(1, 1, ny, nx, 2)

    def forward(self, xs: list[torch.Tensor]) -> list[torch.Tensor] | torch.Tensor:
        raw = []
        for i, x in enumerate(xs):
            p = self.m[i](x)
            b, _, ny, nx = p.shape
            raw.append(p.view(b, self.num_anchors, self.num_outputs, ny, nx).permute(0, 1, 3, 4, 2).contiguous())
        if self.training:
            return raw
        decoded = []
        for i, p in enumerate(raw):
            b, _, ny, nx, _ = p.shape
            xy, wh, rest = p.sigmoid().split((2, 2, self.num_outputs - 4), dim=-1)
            anchor = self.anchors_px[i].view(1, self.num_anchors, 1, 1, 2).to(p.dtype)
            xy = (xy * 2 - 0.5 + self._grid(i, ny, nx, p)) * self.strides[i]
            wh = (wh * 2) ** 2 * anchor
            decoded.append(torch.cat((xy, wh, rest), dim=-1).view(b, -1, self.num_outputs))
        return torch.cat(decoded, dim=1)
