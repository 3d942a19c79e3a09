"""Model builder: YOLOv5's published sizes, output layouts, TIA-YOLOv5's modules, unknown names."""

from __future__ import annotations

import pytest
import torch
from click.testing import CliRunner

from cropline.cli import cli
from cropline.errors import ConfigError
from cropline.models import build_model, list_models
from cropline.models.asff import ASFF
from cropline.models.cffi import CFFI
from cropline.models.info import count_gflops, count_parameters
from cropline.models.transformer import C3TR


@pytest.mark.parametrize(("name", "params"), [("yolov5n", 1_872_157), ("yolov5s", 7_235_389)])
def test_plain_variants_have_yolov5_parameter_counts(name, params):
    # YOLOv5 v6.0 (COCO, 80 classes) prints exactly these counts for yolov5n.yaml / yolov5s.yaml.
    assert count_parameters(build_model(name, num_classes=80))[0] == params


@pytest.mark.parametrize(("name", "gflops"), [("yolov5n", 4.5), ("yolov5s", 16.5)])
def test_gflops_match_published(name, gflops):
    # Published at 640 px with 80 classes: yolov5n 4.5, yolov5s 16.5 (thop MACs x 2, rounded to 0.1).
    model = build_model(name, num_classes=80)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    assert count_gflops(model, 640) == pytest.approx(gflops, rel=0.01)
    assert count_gflops(model, 320) == pytest.approx(count_gflops(model, 640) / 4, rel=0.01)
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in before.items())  # model left untouched


def test_unknown_model_lists_valid_names():
    with pytest.raises(ConfigError) as err:
        build_model("yolov9")
    for name in ("yolov5n", "yolov5s", "tia-yolov5n", "tia-yolov5s"):
        assert name in str(err.value)
    assert set(list_models()) == {"yolov5n", "yolov5s", "tia-yolov5n", "tia-yolov5s", "tia-yolov5n-no-transformer",
                                  "tia-yolov5n-no-cffi", "tia-yolov5n-no-asff"}


@pytest.mark.parametrize(("name", "missing"), [("tia-yolov5n-no-transformer", C3TR), ("tia-yolov5n-no-cffi", CFFI),
                                               ("tia-yolov5n-no-asff", ASFF)])
def test_ablation_variants_lack_exactly_one_addition(name, missing):
    kinds = {type(m) for m in build_model(name).modules()}
    assert missing not in kinds and ({C3TR, CFFI, ASFF} - {missing}) <= kinds


@pytest.mark.parametrize("name", ["yolov5n", "tia-yolov5n"])
def test_output_layouts(name):
    model = build_model(name, num_classes=3, img_size=64)
    x = torch.rand(2, 3, 64, 64)
    model.train()
    raw = model(x)
    assert [tuple(p.shape) for p in raw] == [(2, 3, 8, 8, 8), (2, 3, 4, 4, 8), (2, 3, 2, 2, 8)]
    model.eval()
    with torch.no_grad():
        out = model(x)
    assert out.shape == (2, 3 * (64 + 16 + 4), 8)
    assert torch.all((out[..., 4:] >= 0) & (out[..., 4:] <= 1))  # objectness and class probabilities


def test_tia_variant_has_its_three_modules_and_plain_has_none():
    tia = build_model("tia-yolov5n")
    plain = build_model("yolov5n")
    kinds = {type(m) for m in tia.modules()}
    assert {C3TR, CFFI, ASFF} <= kinds
    assert not ({C3TR, CFFI, ASFF} & {type(m) for m in plain.modules()})
    assert sum(isinstance(m, CFFI) for m in tia.modules()) == 4


def test_config_override_switches_one_module_off():
    model = build_model("tia-yolov5n", asff=False)
    assert model.asff is None and model.config.fusion == "cffi"


def test_head_decode_of_zero_logits_is_cell_centre_and_anchor():
    # σ(0) = 0.5: xy = (2·0.5 − 0.5 + cell)·stride = (cell + 0.5)·stride; wh = (2·0.5)²·anchor = anchor.
    model = build_model("yolov5n", num_classes=1, img_size=64).eval()
    head = model.detect
    for conv in head.m:
        torch.nn.init.zeros_(conv.weight)
        torch.nn.init.zeros_(conv.bias)
    with torch.no_grad():
        out = model(torch.rand(1, 3, 64, 64))[0]
    p3 = out[: 3 * 64].view(3, 8, 8, 6)
    assert torch.allclose(p3[0, 2, 5, :2], torch.tensor([(5 + 0.5) * 8, (2 + 0.5) * 8]))
    assert torch.allclose(p3[1, 0, 0, 2:4], head.anchors_px[0, 1])
    assert torch.allclose(p3[..., 4], torch.tensor(0.5))


def test_head_rebuilds_grid_for_another_input_size():
    torch.manual_seed(0)
    fixed = build_model("yolov5n", img_size=64).eval()
    other = build_model("yolov5n", img_size=96).eval()
    other.load_state_dict(fixed.state_dict())
    x = torch.rand(1, 3, 96, 96)
    with torch.no_grad():
        assert torch.allclose(fixed(x), other(x), atol=1e-5)


def test_model_info_cli():
    result = CliRunner().invoke(cli, ["model", "info", "yolov5n", "--img", "320", "--nc", "80"])
    assert result.exit_code == 0, result.output
    assert "1,872,157 parameters" in result.output and "GFLOPs at 320x320" in result.output
    bad = CliRunner().invoke(cli, ["model", "info", "yolov5x"])
    assert bad.exit_code == 2 and "valid models" in bad.output
