"""Stitching tile detections back onto the source image, merging duplicates and boxes cut by tile borders.

Running a detector per tile gives, for a plant near a tile border, either two copies (when the tiles overlap
and the plant lies in both) or two or more pieces (each tile sees only its part). Both are merged here:

1. Boxes are shifted by their tile's origin. A side of a box is *cut* when it lies within ``edge_tol_px`` of
   its tile's edge and that edge is inside the source image (not the image border).
2. Two boxes of the same class from different tiles may be the same object when (a) their IoU is at least
   ``match_iou`` (a duplicate), or (b) the smaller one is cut, lies mostly inside the other (intersection over
   the smaller area ≥ ``match_ios``) and its uncut sides agree with the other's within ``side_tol`` of the
   other's size (a piece of the whole box), or (c) they are cut at facing sides of neighbouring tiles, touch or
   overlap across that border, and their extents along the border overlap by at least ``abut_overlap`` (1-D
   IoU) — the pieces of one box cut without overlap.
3. Candidate pairs are merged greedily, best score first (IoU, IoS or 1-D IoU), and never so that one group
   holds two boxes of the same tile: two detections in one tile are two objects, however close.
4. Each group becomes one box: each side is the confidence-weighted mean of the members whose side is *not*
   cut, or the outermost side when all members are cut there. Its confidence is the members' maximum.

This needs pairwise comparisons, ``O(N²)`` memory in the number of boxes of one source image (a few thousand
boxes are a few tens of MB).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cropline.datasets.boxes import intersection_area_xyxy, iou_xyxy
from cropline.datasets.tiling import TileWindows
from cropline.detect.base import Detections

_LEFT, _TOP, _RIGHT, _BOTTOM = range(4)


@dataclass(frozen=True)
class StitchParams:
    """Merge thresholds (module docstring, step 2).

    Attributes:
        edge_tol_px: a box side this close to an interior tile edge counts as cut, pixels.
        match_iou: IoU above which two boxes from different tiles are duplicates.
        match_ios: intersection over the smaller box above which a cut box is a piece of the other.
        abut_overlap: 1-D IoU along the border above which two facing cut pieces are one box.
        side_tol: how far a piece's uncut side may be from the whole box's side, fraction of the whole box's size.
    """

    edge_tol_px: float = 2.0
    match_iou: float = 0.5
    match_ios: float = 0.5
    abut_overlap: float = 0.5
    side_tol: float = 0.3


def stitch_detections(tile_detections: Sequence[Detections], windows: TileWindows,
                      params: StitchParams = StitchParams()) -> Detections:
    """Map per-tile detections (tile pixels, same order as ``windows``) to one set in source pixels."""
    if len(tile_detections) != len(windows):
        raise ValueError(f"{len(tile_detections)} tile detections for {len(windows)} tiles")
    names = tile_detections[0].names if tile_detections else ("maize",)
    parts = [(t, d) for t, d in enumerate(tile_detections) if len(d)]
    if not parts:
        return Detections.empty(names)
    origin = windows.xywh_px[:, :2].astype(np.float64)
    xyxy = np.concatenate([d.xyxy_px + np.tile(origin[t], 2) for t, d in parts])
    conf = np.concatenate([d.confidence for _, d in parts])
    cls = np.concatenate([d.class_id for _, d in parts])
    tile = np.concatenate([np.full(len(d), t) for t, d in parts])
    cut = _cut_sides(xyxy, tile, windows, params.edge_tol_px)
    score = _match_score(xyxy, cls, tile, cut, windows, params)
    group = _greedy_groups(score, tile)
    merged_xyxy, merged_conf, merged_cls = [], [], []
    for g in range(group.max() + 1):
        members = np.nonzero(group == g)[0]
        merged_xyxy.append(_merge_box(xyxy[members], conf[members], cut[members]))
        merged_conf.append(conf[members].max())
        merged_cls.append(cls[members[0]])
    return Detections(np.array(merged_xyxy), np.array(merged_conf), np.array(merged_cls), names)


def _cut_sides(xyxy: np.ndarray, tile: np.ndarray, windows: TileWindows, tol: float) -> np.ndarray:
    """``(N, 4)`` bool: is each side (left, top, right, bottom) at an interior edge of the box's tile."""
    x0, y0, w, h = (windows.xywh_px[tile, k].astype(np.float64) for k in range(4))
    width, height = windows.image_wh_px
    cut = np.zeros((len(xyxy), 4), dtype=bool)
    cut[:, _LEFT] = (x0 > 0) & (xyxy[:, 0] - x0 <= tol)
    cut[:, _TOP] = (y0 > 0) & (xyxy[:, 1] - y0 <= tol)
    cut[:, _RIGHT] = (x0 + w < width) & (x0 + w - xyxy[:, 2] <= tol)
    cut[:, _BOTTOM] = (y0 + h < height) & (y0 + h - xyxy[:, 3] <= tol)
    return cut


def _match_score(xyxy: np.ndarray, cls: np.ndarray, tile: np.ndarray, cut: np.ndarray, windows: TileWindows,
                 params: StitchParams) -> np.ndarray:
    """``(N, N)`` float: how well boxes i and j match as one object (0: not a candidate); symmetric."""
    candidate = (cls[:, None] == cls[None, :]) & (tile[:, None] != tile[None, :])
    inter = intersection_area_xyxy(xyxy, xyxy)
    area = (xyxy[:, 2] - xyxy[:, 0]) * (xyxy[:, 3] - xyxy[:, 1])
    iou = iou_xyxy(xyxy, xyxy)
    score = np.where(iou >= params.match_iou, iou, 0.0)

    ios = inter / np.maximum(np.minimum(area[:, None], area[None, :]), 1e-12)
    # piece[i, j]: i is a cut piece of the whole box j (i no larger than j, uncut sides of i agree with j).
    size_j = np.concatenate([xyxy[:, 2:] - xyxy[:, :2]] * 2, axis=1)  # (N, 4): width, height, width, height
    agree = (np.abs(xyxy[:, None, :] - xyxy[None, :, :]) <= params.side_tol * size_j[None, :, :]) | cut[:, None, :]
    piece = ((area[:, None] <= area[None, :]) & cut.any(axis=1)[:, None] & agree.all(axis=2)
             & (ios >= params.match_ios))
    piece = piece | piece.T
    score = np.maximum(score, np.where(piece, ios, 0.0))

    row, col = windows.row[tile], windows.col[tile]
    tol = params.edge_tol_px
    x0, y0 = windows.xywh_px[tile, 0].astype(np.float64), windows.xywh_px[tile, 1].astype(np.float64)
    x1, y1 = x0 + windows.xywh_px[tile, 2], y0 + windows.xywh_px[tile, 3]
    along_v = _overlap_1d(xyxy[:, 1], xyxy[:, 3])
    along_u = _overlap_1d(xyxy[:, 0], xyxy[:, 2])
    # i left of j in one grid row, i cut on its right, j on its left, and both span the band the two tiles
    # share (empty without overlap): i starts left of j's tile, j ends right of i's tile.
    horizontal = ((row[:, None] == row[None, :]) & (col[None, :] == col[:, None] + 1)
                  & cut[:, None, _RIGHT] & cut[None, :, _LEFT]
                  & (xyxy[:, None, 0] <= x0[None, :] + tol) & (xyxy[None, :, 2] >= x1[:, None] - tol)
                  & (along_v >= params.abut_overlap))
    vertical = ((col[:, None] == col[None, :]) & (row[None, :] == row[:, None] + 1)
                & cut[:, None, _BOTTOM] & cut[None, :, _TOP]
                & (xyxy[:, None, 1] <= y0[None, :] + tol) & (xyxy[None, :, 3] >= y1[:, None] - tol)
                & (along_u >= params.abut_overlap))
    score = np.maximum(score, np.where(horizontal | horizontal.T, along_v, 0.0))
    score = np.maximum(score, np.where(vertical | vertical.T, along_u, 0.0))
    return np.where(candidate, score, 0.0)


def _overlap_1d(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Pairwise 1-D IoU of intervals ``[lo, hi]``, ``(N, N)``."""
    inter = np.clip(np.minimum(hi[:, None], hi[None, :]) - np.maximum(lo[:, None], lo[None, :]), 0, None)
    union = np.maximum(hi[:, None], hi[None, :]) - np.minimum(lo[:, None], lo[None, :])
    return inter / np.maximum(union, 1e-12)


def _greedy_groups(score: np.ndarray, tile: np.ndarray) -> np.ndarray:
    """Group index per box: merge pairs best score first, never two boxes of one tile into a group."""
    n = len(score)
    parent = np.arange(n)
    tiles: list[set[int]] = [{int(t)} for t in tile]

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    i_idx, j_idx = np.nonzero(np.triu(score, k=1) > 0)
    for k in np.argsort(-score[i_idx, j_idx], kind="stable"):
        a, b = find(int(i_idx[k])), find(int(j_idx[k]))
        if a == b or tiles[a] & tiles[b]:
            continue
        parent[b] = a
        tiles[a] |= tiles[b]
    roots = np.array([find(i) for i in range(n)])
    _, group = np.unique(roots, return_inverse=True)
    return group


def _merge_box(xyxy: np.ndarray, conf: np.ndarray, cut: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    weight = np.maximum(conf, 1e-6)
    for side in range(4):
        whole = ~cut[:, side]
        if whole.any():
            out[side] = np.average(xyxy[whole, side], weights=weight[whole])
        else:
            out[side] = xyxy[:, side].min() if side in (_LEFT, _TOP) else xyxy[:, side].max()
    for lo, hi in ((_LEFT, _RIGHT), (_TOP, _BOTTOM)):
        if out[hi] < out[lo]:  # sides taken from different members crossed: use the members' union on that axis
            out[lo], out[hi] = xyxy[:, lo].min(), xyxy[:, hi].max()
    return out
