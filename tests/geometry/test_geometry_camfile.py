"""Camera files: round trips in both formats and one clear error per kind of bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.errors import ConfigError
from cropline.geometry import CameraFile, CameraIntrinsics, CameraMount, load_camera_file, save_camera_file

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "calibration" / "d435_paper.yaml"
SHARED_CALIB = REPO.parent / "shared" / "data" / "calib" / "opencv"


def _camera() -> CameraFile:
    intr = CameraIntrinsics.from_pinhole(530.1, 529.7, 321.0, 243.5, 640, 480, (-0.2, 0.05, 0.001, -0.002, 0.01))
    mount = CameraMount(height_mm=2100, pitch_deg=25, roll_deg=0.5, yaw_deg=-1, lateral_mm=30, forward_mm=400)
    return CameraFile(intr, mount, implement_xy_tractor_mm=(0.0, -2500.0), camera_name="test_cam")


@pytest.mark.parametrize("fmt", ["opencv", "ros"])
def test_round_trip(tmp_path: Path, fmt: str) -> None:
    cam = _camera()
    path = save_camera_file(cam, tmp_path / "cam.yaml", fmt=fmt)
    back = load_camera_file(path)
    assert np.allclose(back.intrinsics.camera_matrix, cam.intrinsics.camera_matrix)
    assert np.allclose(back.intrinsics.dist_coeffs, cam.intrinsics.dist_coeffs)
    assert back.mount == cam.mount
    assert back.implement_xy_tractor_mm == cam.implement_xy_tractor_mm
    assert back.camera_name == "test_cam"


def test_no_silent_overwrite(tmp_path: Path) -> None:
    path = save_camera_file(_camera(), tmp_path / "cam.yaml")
    with pytest.raises(ConfigError.__mro__[1]):  # InputError
        save_camera_file(_camera(), path)
    save_camera_file(_camera(), path, force=True)


def test_paper_camera_file() -> None:
    cam = load_camera_file(PAPER)
    assert cam.intrinsics.fx == pytest.approx(421.5221) and cam.intrinsics.cy == pytest.approx(249.8554)
    assert cam.mount.height_mm == 2500 and cam.mount.pitch_deg == 30


@pytest.mark.skipif(not SHARED_CALIB.exists(), reason="../shared/data/calib not present")
def test_reads_opencv_calibration_sample_output() -> None:
    cam = load_camera_file(SHARED_CALIB / "left_intrinsics.yml")
    assert cam.intrinsics.fx == pytest.approx(535.9157, abs=1e-3)
    assert cam.mount is None and cam.metadata["nframes"] == 13
    with pytest.raises(ConfigError, match="no mount"):
        cam.model()


BAD_CASES = {
    "missing": (None, "no such camera file"),
    "malformed": ("%YAML:1.0\n---\nimage_width: [640\n", "not a valid OpenCV YAML"),
    "unknown_mount_field": ("PAPER+mount_pitch_dg: 3\n", "mount_pitch_dg: unknown mount field"),
    "negative_height": ("PAPER:mount_height_mm: 2500.=mount_height_mm: -2500.", "mount_height_mm: must be positive"),
    "pitch_negative": ("PAPER:mount_pitch_deg: 30.=mount_pitch_deg: -45.", "mount_pitch_deg: -45 is outside (0, 90]"),
    "not_yaml": ("image_width: [\n", "not valid YAML"),
}


def _write_case(tmp_path: Path, content: str | None) -> Path:
    path = tmp_path / "bad.yaml"
    if content is None:
        return path
    if content.startswith("PAPER+"):
        path.write_text(PAPER.read_text() + content[len("PAPER+"):])
    elif content.startswith("PAPER:"):
        old, new = content[len("PAPER:"):].split("=")
        path.write_text(PAPER.read_text().replace(old, new))
    else:
        path.write_text(content)
    return path


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_camera_file_one_clear_line_exit_2(tmp_path: Path, case: str) -> None:
    content, expected = BAD_CASES[case]
    path = _write_case(tmp_path, content)
    result = CliRunner().invoke(cli, ["geometry", "footprint", "--calib", str(path)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(path) in lines[0] and expected in lines[0], result.output


def test_unknown_key_warns_or_is_refused_when_strict(tmp_path: Path) -> None:
    path = _write_case(tmp_path, "PAPER+camera_colour: 3\n")
    with pytest.warns(UserWarning, match=r"bad\.yaml: camera_colour: unknown key"):
        cam = load_camera_file(path)
    assert cam.mount.pitch_deg == 30
    with pytest.raises(ConfigError, match="camera_colour: unknown key"):
        load_camera_file(path, strict=True)


def test_footprint_cli_prints_both() -> None:
    result = CliRunner().invoke(cli, ["geometry", "footprint", "--calib", str(PAPER)])
    assert result.exit_code == 0, result.output
    assert "W = 4.58 m, H = 1.25 m" in result.output
    assert "near edge    1.49 m ahead, width 3.86 m" in result.output
