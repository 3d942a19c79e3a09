"""``cropline synth video`` / ``synth frame`` through click's CliRunner: outputs, exit codes, one-line errors."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
from click.testing import CliRunner

from cropline.cli import cli
from cropline.synth.drive import GROUND_TRUTH_COLUMNS, read_ground_truth

REPO = Path(__file__).resolve().parents[2]
PAPER = str(REPO / "calibration" / "d435_paper.yaml")
# Small and quick: a fraction of a second of video over a few rows.
QUICK = ["--duration-s", "0.3", "--fps", "10", "--rows", "5", "--plant-range-m", "8", "--texel-mm", "6",
         "--no-progress"]


def test_drive_cli_video_writes_the_drive_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "drive"
    runner = CliRunner()
    args = ["synth", "video", "--calib", PAPER, "--speed-kmh", "1.56", "--trajectory", "constant+sine",
            "--initial-mm", "30", "--amplitude-mm", "80", "--weeds", "2", "--missing", "0.1", "--seed", "0",
            "--out", str(out), *QUICK]
    res = runner.invoke(cli, args)
    assert res.exit_code == 0, res.output
    assert "wrote 3 frames" in res.output and "ground truth: offset" in res.output
    gt = read_ground_truth(out / "ground_truth.csv")
    assert list(gt) == list(GROUND_TRUTH_COLUMNS)
    assert gt["lateral_mm"][0] == 30.0 and gt["heading_deg"][0] > 0  # sine rising at 0: heading right
    assert cv2.VideoCapture(str(out / "drive.mp4")).get(cv2.CAP_PROP_FRAME_COUNT) == 3

    again = runner.invoke(cli, args)
    assert again.exit_code == 2
    assert "already exists" in again.output and "Traceback" not in again.output
    forced = runner.invoke(cli, [*args, "--force", "--seed", "1", "--no-boxes"])
    assert forced.exit_code == 0, forced.output
    assert not (out / "boxes.csv").exists() and (out / "ground_truth.csv").exists()


def test_drive_cli_bad_options_exit_2_with_one_line(tmp_path):
    runner = CliRunner()
    base = ["synth", "video", "--out", str(tmp_path / "d"), *QUICK]
    for extra, expect in ((["--trajectory", "zigzag"], "zigzag"), (["--stage", "V9"], "V9"),
                          (["--trajectory", "step", "--step-ramp-m", "0"], "heading")):
        res = runner.invoke(cli, [*base, *extra])
        assert res.exit_code == 2, (extra, res.output)
        assert expect in res.output and "Traceback" not in res.output
    bad_calib = tmp_path / "bad.yaml"
    bad_calib.write_text("%YAML:1.0\n---\nimage_width: 640\n")
    res = runner.invoke(cli, [*base, "--calib", str(bad_calib)])
    assert res.exit_code == 2 and "bad.yaml" in res.output and "missing required key" in res.output
    assert not (tmp_path / "d").exists()


def test_drive_cli_frame_writes_a_png(tmp_path):
    out = tmp_path / "frame.png"
    res = CliRunner().invoke(cli, ["synth", "frame", "--lateral-mm", "50", "--heading-deg", "2", "--rows", "5",
                                   "--texel-mm", "6", "--out", str(out)])
    assert res.exit_code == 0, res.output
    img = cv2.imread(str(out))
    assert img.shape == (480, 640, 3) and "maize plants visible" in res.output
    res = CliRunner().invoke(cli, ["synth", "frame", "--out", str(tmp_path / "frame.txt")])
    assert res.exit_code == 2 and ".png" in res.output


def test_drive_cli_group_lists_its_commands():
    res = CliRunner().invoke(cli, ["synth", "--help"])
    assert res.exit_code == 0
    assert "video" in res.output and "frame" in res.output
    if importlib.util.find_spec("cropline.cli.synth_drone") is not None:
        assert "drone" in res.output
    video_help = CliRunner().invoke(cli, ["synth", "video", "--help"]).output
    assert "Example:" in video_help and "cropline synth video" in video_help
