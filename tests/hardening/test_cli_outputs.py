"""One output-safety rule for every command: an output never is, contains or lies inside an input; --force
replaces only what cropline wrote; a symlinked output is refused; a stale temporary folder is cleaned."""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import cv2
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.fileio import MARKER, atomic_dir, clean_stale_temps

REPO = Path(__file__).resolve().parents[2]
PAPER_CAM = REPO / "calibration" / "d435_paper.yaml"
SAMPLE = REPO / "datasets" / "sample_drone"


def _digest(path: Path) -> dict[str, str]:
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


@pytest.fixture()
def field(tmp_path: Path) -> dict[str, Path]:
    """A user's folder: a video, an image, a camera file and a small dataset, all inside ``tmp_path/user``."""
    user = tmp_path / "user"
    shutil.copytree(SAMPLE, user / "ds")
    img = cv2.imread(str(next((user / "ds" / "images").iterdir())))
    writer = cv2.VideoWriter(str(user / "field.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    for _ in range(3):
        writer.write(cv2.resize(img, (640, 480)))
    writer.release()
    cv2.imwrite(str(user / "plot.jpg"), img)
    shutil.copy(PAPER_CAM, user / "cam.yaml")
    (user / "track.nmea").write_text("$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\n")
    return {"user": user, "video": user / "field.avi", "image": user / "plot.jpg", "cam": user / "cam.yaml",
            "ds": user / "ds", "nmea": user / "track.nmea"}


# (command args with {in} for the input, the input key, what --out is when it must *be* the input)
COMMANDS = {
    "offset": (["offset", "{in}", "--no-video", "--quiet"], "video"),
    "offset-calibrated": (["offset", "{in}", "--calib", "{cam}", "--no-video", "--quiet"], "video"),
    "predict": (["predict", "{in}", "--weights", str(REPO / "weights" / "yolov5n-maize.pt")], "image"),
    "dataset tile": (["dataset", "tile", "{in}", "--no-progress"], "ds"),
    "dataset split": (["dataset", "split", "{in}", "--no-progress"], "ds"),
    "calibrate mount": (["calibrate", "mount", "--calib", "{in}", "--height-mm", "2500", "--pitch-deg", "30"], "cam"),
    "gnss xte": (["gnss", "xte", "{in}", "--a", "48.1,11.5", "--b", "48.2,11.5"], "nmea"),
    "eval crbd": (["eval", "crbd", "{in}"], "ds"),
}


def _args(name: str, field: dict[str, Path], out: Path, *extra: str) -> list[str]:
    template, key = COMMANDS[name]
    args = [a.format(**{"in": field[key], "cam": field["cam"]}) for a in template]
    return [*args, "--out", str(out), *extra]


# click's own path checks (an --out that must be a folder but is a file ...) are clean refusals too
CLICK_PATH_CHECKS = ("is a file.", "is a directory.")


def _refused(result, fragment: str) -> None:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and result.output.count("\n") == 1, result.output
    assert fragment in result.output or any(c in result.output for c in CLICK_PATH_CHECKS), result.output


@pytest.mark.parametrize("name", list(COMMANDS))
def test_out_is_the_input(name: str, field: dict[str, Path]) -> None:
    key = COMMANDS[name][1]
    before = _digest(field["user"])
    _refused(CliRunner().invoke(cli, _args(name, field, field[key], "--force")), "is the input")
    assert _digest(field["user"]) == before


@pytest.mark.parametrize("name", list(COMMANDS))
def test_out_contains_the_input(name: str, field: dict[str, Path]) -> None:
    """`cropline offset VIDEO --out VIDEO_DIR --force` where VIDEO_DIR holds the video: refused, video intact."""
    before = _digest(field["user"])
    _refused(CliRunner().invoke(cli, _args(name, field, field["user"], "--force")), "contains the input")
    assert _digest(field["user"]) == before


@pytest.mark.parametrize("name", ["dataset tile", "dataset split", "eval crbd"])
def test_out_inside_an_input_folder(name: str, field: dict[str, Path]) -> None:
    before = _digest(field["user"])
    _refused(CliRunner().invoke(cli, _args(name, field, field["ds"] / "out")), "lies inside the input")
    assert _digest(field["user"]) == before and not (field["ds"] / "out").exists()


@pytest.mark.parametrize("name", list(COMMANDS))
def test_symlinked_out_is_refused_not_replaced(name: str, field: dict[str, Path], tmp_path: Path) -> None:
    target = tmp_path / "elsewhere"
    target.mkdir()
    (target / "precious.txt").write_text("keep")
    link = tmp_path / "link"
    link.symlink_to(target)
    _refused(CliRunner().invoke(cli, _args(name, field, link, "--force")), "symbolic link")
    assert link.is_symlink() and (target / "precious.txt").read_text() == "keep"


@pytest.mark.parametrize("name", list(COMMANDS))
def test_force_never_replaces_a_users_folder(name: str, field: dict[str, Path], tmp_path: Path) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    _refused(CliRunner().invoke(cli, _args(name, field, mine)), "already exists")
    _refused(CliRunner().invoke(cli, _args(name, field, mine, "--force")), "did not write")
    assert (mine / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("name", list(COMMANDS))
def test_out_under_a_file_or_kernel_fs_fails_before_work(name: str, field: dict[str, Path], tmp_path: Path) -> None:
    _refused(CliRunner().invoke(cli, _args(name, field, field["image"] / "out")), "is a file, not a folder")
    _refused(CliRunner().invoke(cli, _args(name, field, Path("/proc/cropline_out"))), "kernel filesystem")
    _refused(CliRunner().invoke(cli, _args(name, field, tmp_path / ("n" * 300))), "255")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_parent(field: dict[str, Path], tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        _refused(CliRunner().invoke(cli, _args("offset", field, ro / "run")), "cannot write")
    finally:
        ro.chmod(0o755)


def test_force_replaces_cropline_output_and_the_printed_path_is_written(field: dict[str, Path],
                                                                         tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = CliRunner().invoke(cli, _args("offset", field, out))
    assert first.exit_code == 0, first.output
    assert (out / MARKER).exists()
    second = CliRunner().invoke(cli, _args("offset", field, out, "--force"))
    assert second.exit_code == 0, second.output
    printed = [line.split(": ", 1)[1] for line in second.output.splitlines() if line.startswith("csv: ")]
    assert printed == [str(out / "offsets.csv")] and Path(printed[0]).exists()


def test_stale_temp_folders_of_a_killed_run_are_cleaned(tmp_path: Path) -> None:
    dead_pid = 2**22 + 12345  # above any pid_max default: never alive
    stale = tmp_path / f".run.{dead_pid}.abcd1234.tmp"
    stale.mkdir()
    (stale / "big.bin").write_bytes(b"\0" * 1000)
    live = tmp_path / f".run.{os.getpid()}.efgh5678.tmp"
    live.mkdir()
    with atomic_dir(tmp_path / "run", force=False) as d:
        (d / "x.txt").write_text("x")
    assert not stale.exists() and live.exists()
    assert clean_stale_temps(tmp_path) == []  # the live one (this process) stays

