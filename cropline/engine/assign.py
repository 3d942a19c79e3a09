"""YOLOv5 target assignment: which (level, anchor, cell) predicts each ground-truth box.

For every level, a box is given to each anchor whose width and height ratios to the box are all within
``anchor_threshold`` (4.0: ``max(r, 1/r) < 4``), in the cell that holds the box centre **and** the two
neighbouring cells nearest to the centre (left or right, above or below: YOLOv5's ±0.5-cell offsets), which
triples the positives and lets the ``2σ − 0.5`` centre decode reach the box from a neighbour.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

#: Cell offsets tried for each box: itself, left, up, right, down (multiplied by ``NEIGHBOUR_REACH``).
_OFFSETS = torch.tensor([[0, 0], [1, 0], [0, 1], [-1, 0], [0, -1]], dtype=torch.float32)
#: How close (in cells) a centre must be to a cell edge for the neighbour across it to be a positive too.
NEIGHBOUR_REACH = 0.5


@dataclass(frozen=True)
class LevelTargets:
    """The positives of one level (``P`` of them).

    Attributes:
        image, anchor, cell_y, cell_x: ``(P,)`` int64 indices into the ``(B, na, ny, nx, ·)`` prediction.
        box: ``(P, 4)`` float, target ``(x, y)`` relative to the cell corner and ``(w, h)``, in cells.
        anchor_wh: ``(P, 2)`` float, the matched anchor's size in cells.
        class_id: ``(P,)`` int64.
    """

    image: torch.Tensor
    anchor: torch.Tensor
    cell_y: torch.Tensor
    cell_x: torch.Tensor
    box: torch.Tensor
    anchor_wh: torch.Tensor
    class_id: torch.Tensor


def assign_targets(targets: torch.Tensor, anchors_cells: list[torch.Tensor], grid_hw: list[tuple[int, int]],
                   anchor_threshold: float = 4.0) -> list[LevelTargets]:
    """Assign ``targets`` ``(M, 6)`` (``image, class, cx, cy, w, h`` normalised) to every level.

    ``anchors_cells[i]`` is ``(na, 2)`` anchor sizes in level-``i`` cells (pixels / stride); ``grid_hw[i]`` the
    level's ``(ny, nx)``.
    """
    device = targets.device
    offsets = _OFFSETS.to(device) * NEIGHBOUR_REACH
    out = []
    for anchors, (ny, nx) in zip(anchors_cells, grid_hw, strict=True):
        na = anchors.shape[0]
        scale = torch.tensor([1, 1, nx, ny, nx, ny], dtype=targets.dtype, device=device)
        t = targets * scale  # (M, 6) in cells
        anchor_idx = torch.arange(na, device=device).repeat_interleave(len(t))  # anchor-major
        t = t.repeat(na, 1)
        ratio = t[:, 4:6] / anchors[anchor_idx]
        keep = torch.maximum(ratio, 1 / ratio).max(dim=1).values < anchor_threshold
        t, anchor_idx = t[keep], anchor_idx[keep]
        gxy = t[:, 2:4]
        gxy_inv = torch.tensor([nx, ny], dtype=t.dtype, device=device) - gxy
        left, up = ((gxy % 1 < NEIGHBOUR_REACH) & (gxy > 1)).T
        right, down = ((gxy_inv % 1 < NEIGHBOUR_REACH) & (gxy_inv > 1)).T
        use = torch.stack((torch.ones_like(left), left, up, right, down))  # (5, P0)
        t = t.repeat(5, 1, 1)[use]
        anchor_idx = anchor_idx.repeat(5, 1)[use]
        shift = (torch.zeros_like(gxy)[None] + offsets[:, None])[use]
        gxy = t[:, 2:4]
        cell = (gxy - shift).long()
        cell_x, cell_y = cell[:, 0].clamp(0, nx - 1), cell[:, 1].clamp(0, ny - 1)
        box = torch.cat((gxy - cell, t[:, 4:6]), dim=1)
        out.append(LevelTargets(t[:, 0].long(), anchor_idx, cell_y, cell_x, box, anchors[anchor_idx],
                                t[:, 1].long()))
    return out
