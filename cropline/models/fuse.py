"""Fold BatchNorm into the preceding convolution for inference (YOLOv5's ``fuse``).

In eval mode ``BN(conv(x)) = γ (W∗x + b − μ) / √(σ² + ε) + β`` is itself a convolution with

    W' = W · γ / √(σ² + ε)          b' = (b − μ) · γ / √(σ² + ε) + β

so each ``Conv2d → BatchNorm2d`` pair becomes one ``Conv2d`` with a bias and the BatchNorm an ``Identity``: one
pass over the activations less per layer, the same outputs to float rounding (about 1e-6 relative). Folded
models are for inference only (the BatchNorm statistics are gone); training never calls this.
"""

from __future__ import annotations

import torch
from torch import nn

from cropline.models.blocks import Conv


def fold_conv_bn(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    """A new ``Conv2d`` (with bias) equal to ``bn(conv(x))`` in eval mode."""
    fused = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding,
                      conv.dilation, conv.groups, bias=True, padding_mode=conv.padding_mode)
    with torch.no_grad():
        w = conv.weight.detach().double()
        scale = bn.weight.detach().double() / torch.sqrt(bn.running_var.detach().double() + bn.eps)
        b = conv.bias.detach().double() if conv.bias is not None else torch.zeros_like(bn.running_mean, dtype=torch.float64)
        fused.weight.copy_((w * scale.view(-1, 1, 1, 1)).to(conv.weight.dtype))
        fused.bias.copy_(((b - bn.running_mean.double()) * scale + bn.bias.detach().double()).to(conv.weight.dtype))
    return fused.to(conv.weight.device)


def fuse_model(model: nn.Module) -> nn.Module:
    """Fold every ``Conv`` block's BatchNorm and every ``Sequential(Conv2d, BatchNorm2d, …)`` pair, in place.

    Returns ``model`` (in eval mode). Safe to call twice (a folded block has no BatchNorm left).
    """
    model.eval()
    for module in list(model.modules()):
        if isinstance(module, Conv) and isinstance(module.bn, nn.BatchNorm2d):
            module.conv = fold_conv_bn(module.conv, module.bn)
            module.bn = nn.Identity()
        elif isinstance(module, nn.Sequential):
            children = list(module.named_children())
            for (name_c, conv), (name_b, bn) in zip(children, children[1:], strict=False):
                if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                    setattr(module, name_c, fold_conv_bn(conv, bn))
                    setattr(module, name_b, nn.Identity())
    model.fused = True
    return model


def count_batchnorms(model: nn.Module) -> int:
    return sum(isinstance(m, nn.BatchNorm2d) for m in model.modules())
