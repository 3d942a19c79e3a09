"""Checkpoints: plain-data round trip, trainer state stripped for shipping, float16 storage."""

from __future__ import annotations

import pytest
import torch
from click.testing import CliRunner

from cropline.cli import cli
from cropline.errors import InputError
from cropline.models import build_model
from cropline.models.checkpoint import (
    ModelSpec,
    load_model,
    read_checkpoint,
    save_checkpoint,
    strip_checkpoint,
)


def test_round_trip_and_strip(tmp_path):
    torch.manual_seed(0)
    model = build_model("yolov5n", num_classes=1, img_size=64)
    spec = ModelSpec("yolov5n", model.config, 1, 64, ("maize",))
    full = save_checkpoint(tmp_path / "last.pt", spec, model.state_dict(), training={"epoch": 3},
                           metrics={"mAP50": 0.5})
    loaded, spec2 = load_model(full)
    assert spec2 == spec
    assert all(torch.equal(v, loaded.state_dict()[k]) for k, v in model.state_dict().items())
    small = strip_checkpoint(full, tmp_path / "ship.pt")
    spec3, payload = read_checkpoint(small)
    assert "training" not in payload and payload["metrics"] == {"mAP50": 0.5} and spec3 == spec
    assert all(v.dtype == torch.float16 for v in payload["state_dict"].values() if v.is_floating_point())
    reloaded, _ = load_model(small)
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        assert torch.allclose(reloaded(x), model.eval()(x), atol=0.05, rtol=0.01)  # float16 rounding only
    with pytest.raises(InputError, match="refusing to overwrite"):
        strip_checkpoint(full, small)
    result = CliRunner().invoke(cli, ["model", "strip", str(full), str(tmp_path / "cli.pt")])
    assert result.exit_code == 0 and "MB" in result.output
    info = CliRunner().invoke(cli, ["model", "info", str(tmp_path / "cli.pt"), "--img", "64"])
    assert info.exit_code == 0 and "yolov5n" in info.output and "maize" in info.output
