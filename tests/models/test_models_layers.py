"""Layers against reference computations: involution vs an nn.Unfold implementation, CFFI, ASFF, attention."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from cropline.models.asff import ASFF
from cropline.models.cffi import CFFI
from cropline.models.involution import Involution
from cropline.models.transformer import C3TR, SelfAttention


def _involution_reference(inv: Involution, x: torch.Tensor) -> torch.Tensor:
    """The involution paper's formulation with nn.Unfold (Im2Col), for comparison."""
    b, c, h, w = x.shape
    k = inv.kernel_size
    kernel = inv.span(inv.reduce(x)).view(b, inv.groups, k * k, h, w).unsqueeze(2)
    cols = F.unfold(x, k, padding=k // 2).view(b, inv.groups, inv.group_channels, k * k, h, w)
    return (kernel * cols).sum(dim=3).view(b, c, h, w)


def test_involution_matches_unfold_reference():
    torch.manual_seed(0)
    for k in (3, 5):
        inv = Involution(32, kernel_size=k, group_channels=8).eval()
        x = torch.randn(2, 32, 9, 7)
        assert torch.allclose(inv(x), _involution_reference(inv, x), atol=1e-5)


def test_cffi_starts_as_plain_concatenation_and_then_learns():
    torch.manual_seed(0)
    cffi = CFFI(32).eval()
    a, b = torch.randn(1, 16, 8, 8), torch.randn(1, 16, 8, 8)
    assert torch.equal(cffi([a, b]), torch.cat([a, b], 1))
    torch.nn.init.ones_(cffi.bn.weight)
    assert not torch.allclose(cffi([a, b]), torch.cat([a, b], 1))


def test_asff_keeps_shapes_and_fuses_all_levels():
    torch.manual_seed(0)
    asff = ASFF((16, 32, 64)).eval()
    xs = [torch.randn(1, 16, 16, 16), torch.randn(1, 32, 8, 8), torch.randn(1, 64, 4, 4)]
    out = asff(xs)
    assert [o.shape for o in out] == [x.shape for x in xs]
    # Every output level depends on every input level.
    for j in range(3):
        changed = [t.clone() for t in xs]
        changed[j] = changed[j] + 1.0
        moved = asff(changed)
        assert all(not torch.allclose(m, o) for m, o in zip(moved, out, strict=True))


def test_self_attention_matches_torch_multihead_attention():
    torch.manual_seed(0)
    attn = SelfAttention(16, num_heads=4)
    ref = torch.nn.MultiheadAttention(16, 4, batch_first=True)
    with torch.no_grad():
        ref.in_proj_weight.copy_(attn.qkv.weight)
        ref.in_proj_bias.copy_(attn.qkv.bias)
        ref.out_proj.weight.copy_(attn.proj.weight)
        ref.out_proj.bias.copy_(attn.proj.bias)
    x = torch.randn(2, 10, 16)
    assert torch.allclose(attn(x), ref(x, x, x, need_weights=False)[0], atol=1e-5)


def test_c3tr_shape():
    block = C3TR(32, 32, n=1, num_heads=4)
    assert block(torch.randn(2, 32, 5, 6)).shape == (2, 32, 5, 6)
