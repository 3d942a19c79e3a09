"""`cropline offset` on bad input: one clear line, a non-zero exit, nothing half-written."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from click.testing import CliRunner

from cropline.cli import cli

REPO = Path(__file__).resolve().parents[2]
PAPER = str(REPO / "calibration" / "d435_paper.yaml")


def _invoke(*args: str):
    return CliRunner().invoke(cli, ["offset", *args, "--quiet"])


def test_unreadable_video(tmp_path: Path) -> None:
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00\x01 definitely not a video" * 100)
    result = _invoke(str(bad), "--calib", PAPER, "--out", str(tmp_path / "run"))
    assert result.exit_code == 2
    assert "broken.mp4: cannot open this video" in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "run").exists()


def test_missing_source(tmp_path: Path) -> None:
    result = _invoke(str(tmp_path / "nope.mp4"), "--calib", PAPER, "--out", str(tmp_path / "run"))
    assert result.exit_code == 2 and "no such video file" in result.output


def test_calibration_for_another_aspect_ratio(tmp_path: Path) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "0001.png"), np.full((480, 856, 3), 100, np.uint8))
    result = _invoke(str(frames), "--calib", PAPER, "--out", str(tmp_path / "run"))
    assert result.exit_code == 2
    assert "calibration is for 640x480 images but the frames are 856x480" in result.output
    assert not (tmp_path / "run").exists()


def test_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("user data")
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "0001.png"), np.full((480, 640, 3), 100, np.uint8))
    result = _invoke(str(frames), "--calib", PAPER, "--out", str(out))
    assert result.exit_code == 2 and "already exists" in result.output and "--force" in result.output
    assert (out / "keep.txt").read_text() == "user data"


def test_camera_file_without_mount(tmp_path: Path) -> None:
    from cropline.geometry import CameraFile, load_camera_file, save_camera_file

    cam = load_camera_file(PAPER)
    path = save_camera_file(CameraFile(cam.intrinsics, None), tmp_path / "intr.yaml")
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "0001.png"), np.full((480, 640, 3), 100, np.uint8))
    result = _invoke(str(frames), "--calib", str(path), "--out", str(tmp_path / "run"))
    assert result.exit_code == 2 and "has no mount_* keys" in result.output


def test_bad_send_spec(tmp_path: Path) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "0001.png"), np.full((480, 640, 3), 100, np.uint8))
    result = _invoke(str(frames), "--calib", PAPER, "--send", "udp:localhost", "--out", str(tmp_path / "run"))
    assert result.exit_code == 2 and "--send" in result.output
