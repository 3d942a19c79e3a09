"""``cropline synth video`` with curved rows and a plant height: options, exact truth, one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from click.testing import CliRunner

from cropline.cli import cli
from cropline.synth.drive import read_ground_truth

REPO = Path(__file__).resolve().parents[2]
PAPER = str(REPO / "calibration" / "d435_paper.yaml")
QUICK = ["--duration-s", "0.3", "--fps", "10", "--rows", "5", "--plant-range-m", "8", "--texel-mm", "6",
         "--no-progress", "--no-boxes"]


def test_video_on_an_arc_and_an_s_curve(tmp_path):
    runner = CliRunner()
    res = runner.invoke(cli, ["synth", "video", "--calib", PAPER, "--speed-kmh", "5", "--row-radius-m", "200",
                              "--plant-height-mm", "120", "--out", str(tmp_path / "arc"), *QUICK])
    assert res.exit_code == 0, res.output
    gt = read_ground_truth(tmp_path / "arc" / "ground_truth.csv")
    np.testing.assert_allclose(gt["curvature_1pm"], 0.005, rtol=1e-6)
    np.testing.assert_allclose(gt["offset_mm"], 0.0, atol=0.01)  # following the curve: no offset
    res = runner.invoke(cli, ["synth", "video", "--calib", PAPER, "--s-curve", "300,60", "--initial-mm", "40",
                              "--out", str(tmp_path / "s"), *QUICK])
    assert res.exit_code == 0, res.output
    gt = read_ground_truth(tmp_path / "s" / "ground_truth.csv")
    assert np.all(gt["curvature_1pm"] <= 0) and gt["curvature_1pm"][-1] < 0  # sin rising: bends left
    np.testing.assert_allclose(gt["offset_mm"], 40.0, atol=0.5)


def test_curved_row_options_refused_with_one_line(tmp_path):
    runner = CliRunner()
    base = ["synth", "video", "--out", str(tmp_path / "d"), *QUICK]
    for extra, expect in ((["--row-radius-m", "10"], "20 m"), (["--s-curve", "300"], "AMPLITUDE_MM,WAVELENGTH_M"),
                          (["--s-curve", "300,2"], "wavelength"),
                          (["--row-radius-m", "500", "--s-curve", "300,60"], "not both")):
        res = runner.invoke(cli, [*base, *extra])
        assert res.exit_code == 2, (extra, res.output)
        assert expect in res.output and "Traceback" not in res.output
    assert not (tmp_path / "d").exists()
