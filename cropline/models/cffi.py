"""CFFI: channel feature fusion with involution (TIA-YOLOv5, Wang et al. 2022).

The paper replaces YOLOv5's plain channel concatenation in the neck with "channel feature fusion with
involution" and gives no further detail. Our reading, chosen to be a drop-in for ``torch.cat``:

1. concatenate the inputs along channels (as YOLOv5 does), ``(B, ΣC_i, H, W)``;
2. run an :class:`~cropline.models.involution.Involution` over the concatenation — its per-pixel kernels are
   generated from *all* the fused channels, so each source's features are re-weighted in space by what the other
   source sees there — followed by BatchNorm and SiLU;
3. add the result to the concatenation (a residual), so the output shape equals the plain concatenation.

The BatchNorm's scale starts at zero, so an untrained CFFI is exactly the concatenation it replaces and training
starts from YOLOv5's behaviour. ``kernel_size`` and ``group_channels`` are config options
(:class:`cropline.models.yolo.YoloConfig`).
"""

from __future__ import annotations

import torch
from torch import nn

from cropline.models.blocks import BN_EPS, BN_MOMENTUM
from cropline.models.involution import Involution


class Concat(nn.Module):
    """Plain YOLOv5 fusion: ``torch.cat`` along channels of same-sized ``(B, C_i, H, W)`` maps."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.channels = channels

    def forward(self, xs: list[torch.Tensor]) -> torch.Tensor:
        return torch.cat(xs, dim=1)


class CFFI(nn.Module):
    """Concatenate, then add an involution refinement: ``[(B, C_i, H, W)]`` → ``(B, ΣC_i, H, W)``."""

    def __init__(self, channels: int, kernel_size: int = 3, group_channels: int = 16) -> None:
        super().__init__()
        self.channels = channels
        self.involution = Involution(channels, kernel_size=kernel_size, group_channels=group_channels)
        self.bn = nn.BatchNorm2d(channels, eps=BN_EPS, momentum=BN_MOMENTUM)
        nn.init.zeros_(self.bn.weight)  # identity at init: starts as the concatenation it replaces
        self.act = nn.SiLU()

    def forward(self, xs: list[torch.Tensor]) -> torch.Tensor:
        x = torch.cat(xs, dim=1)
        return x + self.act(self.bn(self.involution(x)))
