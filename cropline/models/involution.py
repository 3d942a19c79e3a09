"""Involution (Li et al., "Involution: Inverting the Inherence of Convolution for Visual Recognition", CVPR 2021).

Where a convolution shares one kernel over all positions and has one per output channel, involution generates one
``K×K`` kernel per *position* from the features there, and shares it across the channels of a group. Layout:
``(B, C, H, W)`` → ``(B, C, H, W)``, stride 1, ``C`` divisible by ``group_channels``.

Export: the reference implementation gathers the ``K×K`` neighbourhood with ``nn.Unfold`` (ONNX ``Im2Col``, which
TensorRT does not support). Here the neighbourhood is ``K²`` static slices of the zero-padded input, each weighted
by its kernel tap and summed — Pad, Slice, Mul and Add only, the same arithmetic.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from cropline.models.blocks import BN_EPS, BN_MOMENTUM


class Involution(nn.Module):
    """Per-pixel ``kernel_size × kernel_size`` kernels, one per channel group of ``group_channels`` channels.

    The kernel generator is the paper's: 1×1 conv reducing ``C`` by ``reduction`` → BN → ReLU → 1×1 conv to
    ``K²·G`` taps (``G = C / group_channels`` groups).
    """

    def __init__(self, channels: int, kernel_size: int = 3, group_channels: int = 16, reduction: int = 4) -> None:
        super().__init__()
        if kernel_size % 2 != 1:
            raise ValueError(f"Involution: kernel_size must be odd, got {kernel_size}")
        if channels % group_channels:
            raise ValueError(f"Involution: channels {channels} is not a multiple of group_channels {group_channels}")
        self.kernel_size = kernel_size
        self.groups = channels // group_channels
        self.group_channels = group_channels
        c_reduced = max(channels // reduction, 1)
        self.reduce = nn.Sequential(
            nn.Conv2d(channels, c_reduced, 1, bias=False),
            nn.BatchNorm2d(c_reduced, eps=BN_EPS, momentum=BN_MOMENTUM),
            nn.ReLU(),
        )
        self.span = nn.Conv2d(c_reduced, kernel_size * kernel_size * self.groups, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        k = self.kernel_size
        kernel = self.span(self.reduce(x)).view(b, self.groups, 1, k * k, h, w)
        padded = F.pad(x, (k // 2, k // 2, k // 2, k // 2)).view(b, self.groups, self.group_channels, h + k - 1,
                                                                  w + k - 1)
        out = padded[..., 0:h, 0:w] * kernel[:, :, :, 0]
        for tap in range(1, k * k):
            dy, dx = divmod(tap, k)
            out = out + padded[..., dy:dy + h, dx:dx + w] * kernel[:, :, :, tap]
        return out.reshape(b, c, h, w)
