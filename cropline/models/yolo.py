"""YOLOv5 and TIA-YOLOv5 models, built from a :class:`YoloConfig`.

Layout (timm's order): the config, the model class, a private builder, then the registered variants, one line
each. The network is YOLOv5 v6/v7 (CSP-Darknet backbone with C3 stages and SPPF, a PANet neck, the three-level
:class:`~cropline.models.head.Detect` head), scaled by ``depth_multiple`` (C3 repeats) and ``width_multiple``
(channels, rounded up to a multiple of 8) exactly as YOLOv5, so the plain variants have YOLOv5's parameter counts.

TIA-YOLOv5 (Wang et al. 2022) is the same network with three switches on, each a small documented module:

* ``backbone_transformer``: the last backbone C3 (stride 32, before SPPF) becomes a
  :class:`~cropline.models.transformer.C3TR`;
* ``fusion="cffi"``: the four neck concatenations become :class:`~cropline.models.cffi.CFFI`;
* ``asff``: :class:`~cropline.models.asff.ASFF` fuses P3/P4/P5 before the head.

Input: ``(B, 3, H, W)`` float RGB in ``[0, 1]``, ``H`` and ``W`` multiples of 32. Output: see ``Detect``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

from cropline.errors import ConfigError
from cropline.models.asff import ASFF
from cropline.models.blocks import C3, SPPF, Conv
from cropline.models.cffi import CFFI, Concat
from cropline.models.head import DEFAULT_ANCHORS_PX, DEFAULT_STRIDES, Detect
from cropline.models.transformer import C3TR

#: Channel counts are rounded up to a multiple of this (YOLOv5's ``make_divisible``).
CHANNEL_DIVISOR = 8


@dataclass(frozen=True)
class YoloConfig:
    """Everything that defines a model's architecture (stored in every checkpoint).

    Attributes:
        depth_multiple: scales the C3 repeat counts (3, 6, 9, 3 in the backbone; 3 in the neck).
        width_multiple: scales the channel counts (64 … 1024).
        backbone_transformer: C3TR in place of the last backbone C3 (TIA-YOLOv5).
        fusion: ``"concat"`` (YOLOv5) or ``"cffi"`` (TIA-YOLOv5) for the neck's four fusions.
        asff: ASFF over P3/P4/P5 before the head (TIA-YOLOv5).
        transformer_heads: attention heads in C3TR (YOLOv5's C3TR uses 4).
        involution_kernel: CFFI's involution kernel size (3; the involution paper uses 7 in ResNets — 3 keeps the
            neck cheap at stride 8).
        involution_group_channels: channels sharing one involution kernel (16, the involution paper's default).
        asff_weight_channels: channels of ASFF's per-level weight branch (ASFF paper: 16; we use 8 at nano size).
        anchors_px: per level, ``(w, h)`` anchors in input pixels (YOLOv5's COCO anchors by default).
    """

    depth_multiple: float
    width_multiple: float
    backbone_transformer: bool = False
    fusion: Literal["concat", "cffi"] = "concat"
    asff: bool = False
    transformer_heads: int = 4
    involution_kernel: int = 3
    involution_group_channels: int = 16
    asff_weight_channels: int = 8
    anchors_px: tuple[tuple[tuple[float, float], ...], ...] = DEFAULT_ANCHORS_PX

    def __post_init__(self) -> None:
        if self.fusion not in ("concat", "cffi"):
            raise ConfigError(f"unknown fusion {self.fusion!r}; expected 'concat' or 'cffi'", field="fusion")
        if self.depth_multiple <= 0 or self.width_multiple <= 0:
            raise ConfigError("depth_multiple and width_multiple must be positive", field="depth_multiple")
        # JSON/YAML round trips turn tuples into lists; keep the config hashable and comparable.
        object.__setattr__(self, "anchors_px", tuple(tuple(tuple(float(v) for v in a) for a in level)
                                                      for level in self.anchors_px))

    @classmethod
    def from_dict(cls, data: dict) -> YoloConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown model config keys {unknown}; expected some of {sorted(known)}")
        return cls(**data)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class YoloV5(nn.Module):
    """YOLOv5 / TIA-YOLOv5; ``forward`` returns the :class:`Detect` output (raw list in training, decoded in eval)."""

    def __init__(self, config: YoloConfig, num_classes: int = 1, img_size: int = 640) -> None:
        super().__init__()
        if num_classes < 1:
            raise ConfigError(f"num_classes must be >= 1, got {num_classes}", field="nc")
        if img_size % max(DEFAULT_STRIDES):
            raise ConfigError(f"img_size must be a multiple of {max(DEFAULT_STRIDES)}, got {img_size}", field="img")
        self.config = config
        self.num_classes = num_classes
        self.img_size = img_size

        def ch(c: int) -> int:
            return math.ceil(c * config.width_multiple / CHANNEL_DIVISOR) * CHANNEL_DIVISOR

        def n(k: int) -> int:
            return max(round(k * config.depth_multiple), 1)

        def fusion(channels: int) -> nn.Module:
            if config.fusion == "cffi":
                return CFFI(channels, config.involution_kernel, config.involution_group_channels)
            return Concat(channels)

        c1, c2, c3, c4, c5 = ch(64), ch(128), ch(256), ch(512), ch(1024)
        last_stage = (C3TR(c5, c5, n(3), num_heads=config.transformer_heads) if config.backbone_transformer
                      else C3(c5, c5, n(3)))
        # Backbone: P1/2 … P5/32.
        self.stem = Conv(3, c1, 6, 2, 2)
        self.stage2 = nn.Sequential(Conv(c1, c2, 3, 2), C3(c2, c2, n(3)))
        self.stage3 = nn.Sequential(Conv(c2, c3, 3, 2), C3(c3, c3, n(6)))
        self.stage4 = nn.Sequential(Conv(c3, c4, 3, 2), C3(c4, c4, n(9)))
        self.stage5 = nn.Sequential(Conv(c4, c5, 3, 2), last_stage, SPPF(c5, c5, 5))
        # Neck: top-down then bottom-up (PANet).
        self.upsample = nn.Upsample(scale_factor=2, mode="nearest")
        self.lateral5 = Conv(c5, c4, 1)
        self.fuse_td4 = fusion(2 * c4)
        self.csp_td4 = C3(2 * c4, c4, n(3), shortcut=False)
        self.lateral4 = Conv(c4, c3, 1)
        self.fuse_td3 = fusion(2 * c3)
        self.csp_out3 = C3(2 * c3, c3, n(3), shortcut=False)
        self.down3 = Conv(c3, c3, 3, 2)
        self.fuse_bu4 = fusion(2 * c3)
        self.csp_out4 = C3(2 * c3, c4, n(3), shortcut=False)
        self.down4 = Conv(c4, c4, 3, 2)
        self.fuse_bu5 = fusion(2 * c4)
        self.csp_out5 = C3(2 * c4, c5, n(3), shortcut=False)
        self.asff = ASFF((c3, c4, c5), config.asff_weight_channels) if config.asff else None
        self.detect = Detect(num_classes, (c3, c4, c5), config.anchors_px, DEFAULT_STRIDES, img_size)
        self._init_weights()

    def _init_weights(self) -> None:
        self.detect.init_biases()

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The three maps fed to the head: P3/8, P4/16, P5/32."""
        p3 = self.stage3(self.stage2(self.stem(x)))
        p4 = self.stage4(p3)
        p5 = self.stage5(p4)
        lat5 = self.lateral5(p5)
        td4 = self.csp_td4(self.fuse_td4([self.upsample(lat5), p4]))
        lat4 = self.lateral4(td4)
        out3 = self.csp_out3(self.fuse_td3([self.upsample(lat4), p3]))
        out4 = self.csp_out4(self.fuse_bu4([self.down3(out3), lat4]))
        out5 = self.csp_out5(self.fuse_bu5([self.down4(out4), lat5]))
        outs = [out3, out4, out5]
        return self.asff(outs) if self.asff is not None else outs

    def forward(self, x: torch.Tensor) -> list[torch.Tensor] | torch.Tensor:
        return self.detect(self.features(x))


def _create(config: YoloConfig, num_classes: int, img_size: int, **overrides) -> YoloV5:
    if overrides:
        config = YoloConfig.from_dict({**config.to_dict(), **overrides})
    return YoloV5(config, num_classes=num_classes, img_size=img_size)


_TIA = dict(backbone_transformer=True, fusion="cffi", asff=True)

#: The registered variants, one line each (YOLOv5's n/s multiples).
MODEL_CONFIGS: dict[str, YoloConfig] = {
    "yolov5n": YoloConfig(depth_multiple=0.33, width_multiple=0.25),
    "yolov5s": YoloConfig(depth_multiple=0.33, width_multiple=0.50),
    "tia-yolov5n": YoloConfig(depth_multiple=0.33, width_multiple=0.25, **_TIA),
    "tia-yolov5s": YoloConfig(depth_multiple=0.33, width_multiple=0.50, **_TIA),
    # the ablation (benchmarks/tia_ablation.py): TIA-YOLOv5n with one of its three additions taken out
    "tia-yolov5n-no-transformer": YoloConfig(depth_multiple=0.33, width_multiple=0.25,
                                             **{**_TIA, "backbone_transformer": False}),
    "tia-yolov5n-no-cffi": YoloConfig(depth_multiple=0.33, width_multiple=0.25, **{**_TIA, "fusion": "concat"}),
    "tia-yolov5n-no-asff": YoloConfig(depth_multiple=0.33, width_multiple=0.25, **{**_TIA, "asff": False}),
}


def list_models() -> list[str]:
    return sorted(MODEL_CONFIGS)


def model_config(name: str) -> YoloConfig:
    """The registered config for ``name``; an unknown name raises a ConfigError listing the valid ones."""
    try:
        return MODEL_CONFIGS[name]
    except KeyError:
        raise ConfigError(f"unknown model {name!r}; valid models: {', '.join(list_models())}",
                          field="model") from None


def build_model(name: str, num_classes: int = 1, img_size: int = 640, **overrides) -> YoloV5:
    """Build a registered variant; ``overrides`` replace :class:`YoloConfig` fields (e.g. ``asff=False``)."""
    return _create(model_config(name), num_classes, img_size, **overrides)
