"""Shipped files are found by name from any working directory (cropline.resources and the CLI defaults)."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.errors import InputError
from cropline.resources import PACKAGE_DATA, find_shipped, list_shipped, resolve_shipped

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def elsewhere(tmp_path, monkeypatch):
    """Run from an empty folder outside the repository."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_package_data_copies_match_the_repository_files():
    copies = [p for p in PACKAGE_DATA.rglob("*") if p.is_file()]
    assert copies, "cropline/data is empty"
    for copy in copies:
        original = REPO / copy.relative_to(PACKAGE_DATA)
        assert original.is_file(), f"{copy} has no original at {original}"
        assert copy.read_bytes() == original.read_bytes(), f"{copy} differs from {original}: copy it again"


@pytest.mark.parametrize("name", ["d435_paper", "d435_paper.yaml", "calibration/d435_paper.yaml"])
def test_calibration_by_name_from_any_folder(elsewhere, name):
    path = resolve_shipped("calibration", name)
    assert path.is_absolute() and path.name == "d435_paper.yaml"


def test_weights_and_recipes_by_name(elsewhere):
    if not (REPO / "weights" / "yolov5n-maize.pt").is_file():
        pytest.skip("no shipped weights in this checkout")
    assert resolve_shipped("weights", "yolov5n-maize") == REPO / "weights" / "yolov5n-maize.pt"
    assert resolve_shipped("weights", "weights/tia-yolov5n-maize.pt").name == "tia-yolov5n-maize.pt"
    assert resolve_shipped("datasets", "maize_uav").name == "recipe.yaml"
    assert resolve_shipped("datasets", "maize_paper").name == "maize_paper.yaml"
    assert "yolov5n-maize" in list_shipped("weights") and "maize_uav" in list_shipped("datasets")


def test_a_user_file_wins_over_the_shipped_one(elsewhere):
    (elsewhere / "calibration").mkdir()
    mine = elsewhere / "calibration" / "d435_paper.yaml"
    mine.write_text("mine")
    assert resolve_shipped("calibration", "calibration/d435_paper.yaml") == Path("calibration/d435_paper.yaml")


def test_unknown_names_list_what_ships(elsewhere):
    assert find_shipped("calibration", "nope") is None
    assert find_shipped("calibration", "../calibration/d435_paper.yaml") is None  # no escaping the shipped folder
    with pytest.raises(InputError, match="d435_paper"):
        resolve_shipped("calibration", "nope", field="--calib")


def test_readme_geometry_footprint_from_a_temp_folder(elsewhere):
    for calib in ("d435_paper", "calibration/d435_paper.yaml"):
        result = CliRunner().invoke(cli, ["geometry", "footprint", "--calib", calib])
        assert result.exit_code == 0, result.output
        assert "exact footprint" in result.output


def test_detector_by_shipped_name(elsewhere):
    if not (REPO / "weights" / "yolov5n-maize.pt").is_file():
        pytest.skip("no shipped weights in this checkout")
    from cropline.detect.factory import build_detector

    assert build_detector("yolov5n-maize").names == ("maize",)
    with pytest.raises(InputError, match="shipped weights"):
        build_detector("no-such-model")


def test_detector_by_role(elsewhere):
    """``--detector forward`` / ``drone`` name the shipped cab-camera and drone models, from any folder."""
    from cropline.detect.factory import ALIASES, build_detector
    from cropline.detect.yolo import YoloDetector

    for role, name in ALIASES.items():
        if (REPO / "weights" / f"{name}.pt").is_file():
            det = build_detector(role)
            assert isinstance(det, YoloDetector) and det.names == ("maize",)
        else:
            with pytest.raises(InputError, match=f"--detector {role} means the shipped weights {name}.pt"):
                build_detector(role)


def test_weights_by_role_in_every_command(elsewhere):
    """``--weights forward`` (predict, val, export) resolves as ``--detector forward`` does; a file named like the
    role wins; a role whose file is missing says so."""
    from cropline.resources import WEIGHT_ROLES, resolve_shipped

    for role, name in WEIGHT_ROLES.items():
        if (REPO / "weights" / f"{name}.pt").is_file():
            assert resolve_shipped("weights", role) == REPO / "weights" / f"{name}.pt"
    own = Path("forward.pt")
    own.write_bytes(b"x")
    assert resolve_shipped("weights", "forward.pt") == own
    with pytest.raises(InputError, match="no such file"):
        resolve_shipped("weights", "no-such-role")
    Path("runs").mkdir()
    with pytest.raises(InputError, match="is a folder"):
        resolve_shipped("weights", "runs")


@pytest.mark.slow
def test_readme_bench_from_a_temp_folder(elsewhere):
    """The README's ``cropline bench`` line (default --calib), with few frames."""
    if not (REPO / "weights" / "tia-yolov5n-maize.pt").is_file():
        pytest.skip("no shipped weights in this checkout")
    args = ["bench", "--model", "weights/tia-yolov5n-maize.pt", "--backend", "onnxruntime", "--img", "416",
            "--threads", "1", "--frames", "3", "--warmup", "1", "--model-runs", "2", "--quiet",
            "--out", str(elsewhere / "bench")]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert (elsewhere / "bench" / "bench.json").is_file()
