"""C3TR: a C3 block whose bottleneck stack is a transformer encoder (TIA-YOLOv5's backbone addition).

TIA-YOLOv5 (Wang et al. 2022) adds "a transformer encoder block" to the backbone and says no more. We follow
YOLOv5's own C3TR pattern (Vaswani et al. 2017 self-attention over the flattened feature map, as in YOLOv5 v6's
``TransformerBlock``): a learned linear position embedding, then ``n`` layers of multi-head self-attention and a
two-layer feed-forward, each with a residual and — as in YOLOv5's C3TR — no LayerNorm. It sits at the last
backbone stage (stride 32, just before SPPF), where the map is smallest and attention over all ``H·W`` positions
is cheap.

Attention is written with plain matmul + softmax (not ``nn.MultiheadAttention``) so that it exports to ONNX as
MatMul/Softmax and to TensorRT without a fused attention kernel. Tensors are ``(B, C, H, W)`` at the block edges
and ``(B, L, C)`` with ``L = H·W`` inside.
"""

from __future__ import annotations

import torch
from torch import nn

from cropline.models.blocks import C3, Conv


class SelfAttention(nn.Module):
    """Multi-head self-attention on ``(B, L, C)``; ``C`` must divide by ``num_heads``."""

    def __init__(self, channels: int, num_heads: int) -> None:
        super().__init__()
        if channels % num_heads:
            raise ValueError(f"SelfAttention: channels {channels} is not a multiple of num_heads {num_heads}")
        self.num_heads = num_heads
        self.head_dim = channels // num_heads
        self.scale = self.head_dim ** -0.5
        self.qkv = nn.Linear(channels, 3 * channels, bias=True)
        self.proj = nn.Linear(channels, channels, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, length, c = x.shape
        qkv = self.qkv(x).reshape(b, length, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]  # each (B, heads, L, head_dim)
        attn = torch.softmax((q * self.scale) @ k.transpose(-2, -1), dim=-1)
        return self.proj((attn @ v).transpose(1, 2).reshape(b, length, c))


class TransformerLayer(nn.Module):
    """Self-attention + feed-forward (``C → C → C``, bias-free as in YOLOv5), each with a residual."""

    def __init__(self, channels: int, num_heads: int) -> None:
        super().__init__()
        self.attn = SelfAttention(channels, num_heads)
        self.fc1 = nn.Linear(channels, channels, bias=False)
        self.fc2 = nn.Linear(channels, channels, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(x)
        return x + self.fc2(self.fc1(x))


class TransformerBlock(nn.Module):
    """``(B, c_in, H, W)`` → ``(B, c_out, H, W)``: optional 1×1 conv, position embedding, ``n`` layers."""

    def __init__(self, c_in: int, c_out: int, num_heads: int, n: int) -> None:
        super().__init__()
        self.conv = Conv(c_in, c_out) if c_in != c_out else nn.Identity()
        self.pos_embed = nn.Linear(c_out, c_out)  # learned position embedding from the features themselves
        self.layers = nn.Sequential(*(TransformerLayer(c_out, num_heads) for _ in range(n)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        b, c, h, w = x.shape
        seq = x.flatten(2).transpose(1, 2)  # (B, H·W, C)
        seq = self.layers(seq + self.pos_embed(seq))
        return seq.transpose(1, 2).reshape(b, c, h, w)


class C3TR(C3):
    """C3 with a :class:`TransformerBlock` (``num_heads`` heads, default 4 as in YOLOv5) in place of bottlenecks."""

    def __init__(self, c_in: int, c_out: int, n: int = 1, shortcut: bool = True, expansion: float = 0.5,
                 num_heads: int = 4) -> None:
        super().__init__(c_in, c_out, n, shortcut, expansion)
        c_hidden = int(c_out * expansion)
        self.m = TransformerBlock(c_hidden, c_hidden, num_heads, n)
