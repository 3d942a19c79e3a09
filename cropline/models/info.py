"""Model size and cost: parameter count and GFLOPs at a given input size.

GFLOPs are counted with :class:`torch.utils.flop_counter.FlopCounterMode` on one ``(1, 3, img, img)`` forward in
eval mode: convolutions and matrix products at 2 FLOPs per multiply-add, which is the convention behind YOLOv5's
published numbers (thop MACs × 2); element-wise ops (activations, involution's tap products) are not counted.
With 80 classes at 640 px this gives yolov5n 1.87 M / 4.47 GFLOPs and yolov5s 7.24 M / 16.4 GFLOPs, against the
published 1.9 M / 4.5 and 7.2 M / 16.5.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode


@dataclass(frozen=True)
class ModelInfo:
    """Size of one model. ``gflops`` is for one image of ``img_size × img_size`` pixels."""

    name: str
    num_classes: int
    img_size: int
    parameters: int
    gradients: int
    gflops: float
    layers: int

    def summary(self) -> str:
        return (f"{self.name}: {self.layers} layers, {self.parameters:,} parameters, {self.gradients:,} gradients, "
                f"{self.gflops:.2f} GFLOPs at {self.img_size}x{self.img_size} ({self.num_classes} classes)")


def count_parameters(model: nn.Module) -> tuple[int, int]:
    """``(all parameters, trainable parameters)``."""
    params = list(model.parameters())
    return sum(p.numel() for p in params), sum(p.numel() for p in params if p.requires_grad)


def count_gflops(model: nn.Module, img_size: int) -> float:
    """GFLOPs of one eval-mode forward on a ``(1, 3, img_size, img_size)`` input.

    The count runs on a copy of the model on PyTorch's ``meta`` device (shapes only, no arithmetic), so it
    costs milliseconds at any size and leaves ``model`` untouched.
    """
    shadow = copy.deepcopy(model).to("meta").eval()
    x = torch.zeros(1, 3, img_size, img_size, device="meta")
    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():
        shadow(x)
    return counter.get_total_flops() / 1e9


def model_info(model: nn.Module, name: str, img_size: int) -> ModelInfo:
    """Parameters, GFLOPs and leaf-layer count of ``model`` (a :class:`~cropline.models.yolo.YoloV5`)."""
    total, trainable = count_parameters(model)
    layers = sum(1 for m in model.modules() if not list(m.children()))
    return ModelInfo(name=name, num_classes=int(getattr(model, "num_classes", 0)), img_size=img_size,
                     parameters=total, gradients=trainable, gflops=count_gflops(model, img_size), layers=layers)
