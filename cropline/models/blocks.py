"""YOLOv5 building blocks: ``Conv``, ``Bottleneck``, ``C3``, ``SPPF``.

These follow YOLOv5 v6/v7 (Jocher et al., https://github.com/ultralytics/yolov5, re-written here from the
published architecture, not copied): every convolution is Conv2d → BatchNorm2d → SiLU with "same" padding, and
``C3`` is the CSP bottleneck with three convolutions. All blocks take and return ``(B, C, H, W)`` float tensors.
"""

from __future__ import annotations

import torch
from torch import nn

#: BatchNorm settings used by YOLOv5 (eps 1e-3, momentum 0.03); kept so trained statistics behave the same.
BN_EPS = 1e-3
BN_MOMENTUM = 0.03


def same_padding(kernel_size: int, dilation: int = 1) -> int:
    """Padding that keeps the spatial size for stride 1 (odd kernels)."""
    return dilation * (kernel_size - 1) // 2


class Conv(nn.Module):
    """Conv2d (no bias) → BatchNorm2d → activation; ``(B, c_in, H, W)`` → ``(B, c_out, H/stride, W/stride)``."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int = 1, stride: int = 1, padding: int | None = None,
                 groups: int = 1, act_layer: type[nn.Module] | None = nn.SiLU) -> None:
        super().__init__()
        padding = same_padding(kernel_size) if padding is None else padding
        self.conv = nn.Conv2d(c_in, c_out, kernel_size, stride, padding, groups=groups, bias=False)
        self.bn = nn.BatchNorm2d(c_out, eps=BN_EPS, momentum=BN_MOMENTUM)
        self.act = act_layer() if act_layer is not None else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))


class Bottleneck(nn.Module):
    """1×1 then 3×3 convolution with an optional residual (used when ``shortcut`` and ``c_in == c_out``)."""

    def __init__(self, c_in: int, c_out: int, shortcut: bool = True, expansion: float = 0.5) -> None:
        super().__init__()
        c_hidden = int(c_out * expansion)
        self.cv1 = Conv(c_in, c_hidden, 1)
        self.cv2 = Conv(c_hidden, c_out, 3)
        self.add = shortcut and c_in == c_out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.cv2(self.cv1(x))
        return x + y if self.add else y


class C3(nn.Module):
    """CSP bottleneck with three convolutions (YOLOv5's main stage block).

    Two 1×1 branches of ``c_out / 2`` channels; one runs through ``n`` bottlenecks (``self.m``), then both are
    concatenated and fused by a 1×1 convolution. Subclasses (``C3TR``) swap ``self.m`` for another block stack.
    """

    def __init__(self, c_in: int, c_out: int, n: int = 1, shortcut: bool = True, expansion: float = 0.5) -> None:
        super().__init__()
        c_hidden = int(c_out * expansion)
        self.cv1 = Conv(c_in, c_hidden, 1)
        self.cv2 = Conv(c_in, c_hidden, 1)
        self.cv3 = Conv(2 * c_hidden, c_out, 1)
        self.m: nn.Module = nn.Sequential(*(Bottleneck(c_hidden, c_hidden, shortcut, expansion=1.0) for _ in range(n)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.cv3(torch.cat((self.m(self.cv1(x)), self.cv2(x)), dim=1))


class SPPF(nn.Module):
    """Spatial pyramid pooling, fast: three chained ``k×k`` max-pools (equivalent to SPP with k, 2k-1, 3k-2)."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int = 5) -> None:
        super().__init__()
        c_hidden = c_in // 2
        self.cv1 = Conv(c_in, c_hidden, 1)
        self.cv2 = Conv(c_hidden * 4, c_out, 1)
        self.pool = nn.MaxPool2d(kernel_size=kernel_size, stride=1, padding=kernel_size // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.cv1(x)
        y1 = self.pool(x)
        y2 = self.pool(y1)
        return self.cv2(torch.cat((x, y1, y2, self.pool(y2)), dim=1))
