"""A short rendered drive and one logged run of it, shared by the record tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.synth.drive import DriveSpec, render_drive
from cropline.synth.field import FieldSpec
from cropline.synth.trajectory import TrajectorySpec

FRAMES = 8


@pytest.fixture(scope="package")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("drive") / "d"
    spec = DriveSpec(speed_kmh=2.0, duration_s=FRAMES / 10.0, fps=10.0, seed=3,
                     trajectory=TrajectorySpec(kinds=("constant",), initial_mm=-30.0),
                     field=FieldSpec(missing_rate=0.1, seed=3, length_mm=6000.0))
    render_drive(spec, None, out, progress=False)
    return out


@pytest.fixture(scope="package")
def logged_run(drive: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """``(run folder, run.mcap)`` of ``cropline offset --log`` over the drive."""
    pytest.importorskip("mcap")
    base = tmp_path_factory.mktemp("logged")
    run, log = base / "run", base / "run.mcap"
    result = CliRunner().invoke(cli, ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"),
                                      "--speed-kmh", "2", "--out", str(run), "--quiet", "--no-video",
                                      "--log", str(log)])
    assert result.exit_code == 0, result.output
    return run, log
