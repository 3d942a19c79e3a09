"""ASFF: adaptive spatial feature fusion (Liu, Huang & Wang, "Learning Spatial Fusion for Single-Shot Object
Detection", 2019), used by TIA-YOLOv5 in the prediction head over P3/P4/P5.

For each output level ``l`` every level's map is resized to level ``l``'s resolution and channel count, a 1×1
"weight" conv per level squeezes it to ``weight_channels`` channels, and a 1×1 conv over their concatenation
gives three logits per pixel; their softmax weights the three resized maps, whose sum goes through a 3×3 conv.

Resizing as in the ASFF paper: 2× down is a stride-2 3×3 conv, 4× down a stride-2 max-pool then a stride-2 3×3
conv; up is a 1×1 conv then nearest-neighbour ``nn.Upsample`` by a constant factor (a constant-scale Resize in
ONNX, which TensorRT accepts). ``weight_channels`` (16 in the paper; default 8 for the nano models) is a config
option. Inputs and outputs: three ``(B, C_l, H/s_l, W/s_l)`` maps, strides ``s = 8, 16, 32``.
"""

from __future__ import annotations

import torch
from torch import nn

from cropline.models.blocks import Conv


def _resizer(c_in: int, c_out: int, level_from: int, level_to: int) -> nn.Module:
    """Map a level-``level_from`` feature to level ``level_to``'s channels and size (levels 0=P3, 1=P4, 2=P5)."""
    step = level_to - level_from
    if step == 0:
        return Conv(c_in, c_out, 1) if c_in != c_out else nn.Identity()
    if step == 1:
        return Conv(c_in, c_out, 3, 2)
    if step == 2:
        return nn.Sequential(nn.MaxPool2d(3, 2, 1), Conv(c_in, c_out, 3, 2))
    return nn.Sequential(Conv(c_in, c_out, 1), nn.Upsample(scale_factor=2 ** (-step), mode="nearest"))


class ASFFLevel(nn.Module):
    """The fused map for one output level, from all three input levels."""

    def __init__(self, level: int, channels: tuple[int, int, int], weight_channels: int = 8) -> None:
        super().__init__()
        c_out = channels[level]
        self.resize = nn.ModuleList(_resizer(c, c_out, i, level) for i, c in enumerate(channels))
        self.weight = nn.ModuleList(Conv(c_out, weight_channels, 1) for _ in channels)
        self.weight_logits = nn.Conv2d(weight_channels * len(channels), len(channels), 1)
        self.out = Conv(c_out, c_out, 3)

    def forward(self, xs: list[torch.Tensor]) -> torch.Tensor:
        resized = [r(x) for r, x in zip(self.resize, xs, strict=True)]
        logits = self.weight_logits(torch.cat([w(x) for w, x in zip(self.weight, resized, strict=True)], dim=1))
        alpha = torch.softmax(logits, dim=1)  # (B, 3, H, W), sums to 1 over levels
        fused = resized[0] * alpha[:, 0:1] + resized[1] * alpha[:, 1:2] + resized[2] * alpha[:, 2:3]
        return self.out(fused)


class ASFF(nn.Module):
    """ASFF over (P3, P4, P5); returns the three fused maps with unchanged shapes."""

    def __init__(self, channels: tuple[int, int, int], weight_channels: int = 8) -> None:
        super().__init__()
        self.levels = nn.ModuleList(ASFFLevel(i, channels, weight_channels) for i in range(len(channels)))

    def forward(self, xs: list[torch.Tensor]) -> list[torch.Tensor]:
        return [level(xs) for level in self.levels]
