"""Hostile checkpoints: one InputError naming the file and the field, never a pickle traceback."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from cropline.cli import cli
from cropline.errors import InputError
from cropline.models.checkpoint import ModelSpec, load_model, read_checkpoint, save_checkpoint
from cropline.models.yolo import build_model

SIZE = 64


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    model = build_model("yolov5n", num_classes=1, img_size=SIZE)
    spec = ModelSpec("yolov5n", model.config, 1, SIZE, ("maize",))
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "good.pt", spec, model.state_dict())


def _edited(good: Path, tmp_path: Path, edit) -> Path:
    payload = torch.load(good, map_location="cpu", weights_only=True)
    edit(payload)
    path = tmp_path / "bad.pt"
    torch.save(payload, path)
    return path


def _set_model(key, value):
    def edit(p):
        p["model"][key] = value
    return edit


def _set(key, value):
    def edit(p):
        p[key] = value
    return edit


def _nan_weight(p):
    name = next(k for k, v in p["state_dict"].items() if v.is_floating_point())
    p["state_dict"][name] = torch.full_like(p["state_dict"][name], float("nan"))


CASES = {
    "img_size_negative": (_set_model("img_size", -5), "model.img_size: expected a multiple of 32 in [32, 8192], got -5"),
    "img_size_zero": (_set_model("img_size", 0), "model.img_size: expected a multiple of 32 in [32, 8192], got 0"),
    "img_size_huge": (_set_model("img_size", 2**40), "model.img_size: expected a multiple of 32 in [32, 8192]"),
    "img_size_text": (_set_model("img_size", "640"), "model.img_size: expected an integer, got '640'"),
    "no_classes": (_set("names", []), "names: expected a non-empty list of class names"),
    "empty_name": (_set("names", [""]), "names: expected a non-empty list of class names"),
    "class_count_mismatch": (_set_model("num_classes", 3), "model.num_classes: is 3 but the checkpoint names 1 classes"),
    "no_model": (_set("model", None), "model: missing or incomplete"),
    "bad_config": (_set_model("config", {"depth": 1}), "model.config: unknown model config keys ['depth']"),
    "no_weights": (_set("state_dict", {}), "state_dict: missing, empty or not a mapping of tensors"),
    "nan_weights": (_nan_weight, "state_dict: weight"),
    "foreign_format": (_set("format", "ultralytics"), "not a cropline checkpoint (format 'ultralytics'"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_hostile_checkpoint(good: Path, tmp_path: Path, case: str) -> None:
    edit, expected = CASES[case]
    path = _edited(good, tmp_path, edit)
    with pytest.raises(InputError) as info:
        read_checkpoint(path)
    assert str(info.value).startswith(f"{path}: {expected}")


def test_random_bytes_and_a_bare_state_dict(good: Path, tmp_path: Path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_bytes(bytes(range(256)) * 16)
    with pytest.raises(InputError) as info:
        read_checkpoint(junk)
    assert str(info.value).startswith(f"{junk}: not a readable checkpoint (") and "\n" not in str(info.value)
    bare = tmp_path / "bare.pt"
    torch.save(build_model("yolov5n", num_classes=1, img_size=SIZE).state_dict(), bare)
    with pytest.raises(InputError, match=r"bare\.pt: is a bare state dict"):
        load_model(bare)


@pytest.mark.parametrize("case", ["img_size_negative", "no_classes"])
def test_hostile_checkpoint_cli_exit_2(good: Path, tmp_path: Path, case: str) -> None:
    edit, expected = CASES[case]
    path = _edited(good, tmp_path, edit)
    result = CliRunner().invoke(cli, ["model", "info", str(path)])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output and f"{path}: {expected}" in result.output


def test_good_checkpoint_still_loads(good: Path) -> None:
    model, spec = load_model(good)
    assert spec.img_size == SIZE and spec.names == ("maize",) and not model.training
