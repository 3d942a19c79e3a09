"""``cropline export`` and ``cropline bench`` through the CLI: exit codes, output, refusals."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from cropline.cli import cli

CALIB = Path(__file__).resolve().parents[2] / "calibration" / "d435_paper.yaml"


def test_export_writes_checks_and_reports(v5_checkpoint, tmp_path):
    out = tmp_path / "v5.onnx"
    result = CliRunner().invoke(cli, ["export", str(v5_checkpoint), "--out", str(out), "--check-count", "1"])
    assert result.exit_code == 0, result.output
    assert out.is_file() and "wrote" in result.output
    assert "ScatterND 0, dynamic Resize 0, dynamic Range 0" in result.output
    assert "onnxruntime-cpu vs torch" in result.output and "opencv-cpu vs torch" in result.output
    assert result.output.count("identical boxes on 1/1 images") == 2
    assert "synthetic drone images" in result.output
    again = CliRunner().invoke(cli, ["export", str(v5_checkpoint), "--out", str(out), "--no-check"])
    assert again.exit_code == 2 and "refusing to overwrite" in again.output


def test_export_for_a_frame_size_is_rectangular_and_checked(v5_checkpoint, tmp_path):
    out = tmp_path / "rect.onnx"
    result = CliRunner().invoke(cli, ["export", str(v5_checkpoint), "--frame-size", "640x480", "--out", str(out),
                                      "--check-count", "1"])
    assert result.exit_code == 0, result.output
    assert "input 1x3x96x128" in result.output  # 480·128/640 = 96: no padding at all
    assert result.output.count("identical boxes on 1/1 images") == 2
    for bad, fragment in ((["--frame-size", "640x480", "--dynamic"], "conflicts with --dynamic"),
                          (["--frame-size", "0x480"], "'--frame-size'")):
        refused = CliRunner().invoke(cli, ["export", str(v5_checkpoint), *bad, "--out", str(tmp_path / "b.onnx")])
        assert refused.exit_code == 2 and fragment in refused.output, refused.output
        assert not (tmp_path / "b.onnx").exists()


@pytest.mark.skipif(importlib.util.find_spec("tensorrt") is not None, reason="tensorrt is installed here")
def test_engine_without_tensorrt_exits_3_with_how_to(tia_checkpoint, tmp_path):
    result = CliRunner().invoke(cli, ["export", str(tia_checkpoint), "--format", "engine",
                                      "--out", str(tmp_path / "x.engine")])
    assert result.exit_code == 3
    assert "tensorrt Python package is not installed" in result.output and "JetPack" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "x.engine").exists()


def test_export_rejects_bad_options(tia_checkpoint, tmp_path):
    result = CliRunner().invoke(cli, ["export", str(tia_checkpoint), "--opset", "11", "--out",
                                      str(tmp_path / "a.onnx")])
    assert result.exit_code == 2 and "opset" in result.output and "11" in result.output  # click range or ours


def test_bench_cli_model_only(tmp_path):
    out = tmp_path / "bench"
    result = CliRunner().invoke(cli, ["bench", "--model", "yolov5n", "--backend", "onnxruntime", "--img", "64",
                                      "--model-only", "--model-runs", "3", "--warmup", "1", "--calib", str(CALIB),
                                      "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    assert "model-only" in result.output and "FPS" in result.output and "machine:" in result.output
    assert json.loads((out / "bench.json").read_text())["model_only"]["n"] == 3
    bad = CliRunner().invoke(cli, ["bench", "--model", "yolov9x", "--calib", str(CALIB), "--out",
                                   str(tmp_path / "b2"), "--quiet"])
    assert bad.exit_code == 2 and "valid models" in bad.output
