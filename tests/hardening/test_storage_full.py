"""A full, capped or failing disk: nothing already written is lost, no half row, one line, no crash report.

Found by filling a 200 kB tmpfs under `cropline offset`: OpenCV's video writer filled it without a word, then the CSV
write raised and the run ended as "internal error ... please report it", with a CSV cut in the middle of a row; on a
full disk `synth video` said its OpenCV "lacks the FFMPEG backend".
"""

from __future__ import annotations

import csv
import errno
import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.offset import run as run_module
from cropline.offset.run import CSV_COLUMNS, _CsvRows

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("storage") / "drive"
    res = CliRunner().invoke(cli, ["synth", "video", "--out", str(out), "--duration-s", "1", "--speed-kmh", "5",
                                   "--no-progress"])
    assert res.exit_code == 0, res.output
    return out


def _rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def _offset_args(drive: Path, out: Path, *extra: str) -> list[str]:
    return ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"), "--out", str(out),
            "--quiet", *extra]


def test_a_row_that_cannot_be_written_is_cut_off_again(tmp_path):
    rows = _CsvRows(tmp_path / "offsets.csv")
    rows.write(CSV_COLUMNS)
    rows.write(range(len(CSV_COLUMNS)))
    good = (tmp_path / "offsets.csv").read_bytes()
    real_write = rows._fh.write

    def half_then_full(data):  # the disk fills in the middle of the row, as a short write then ENOSPC
        if len(data) > 4:
            return real_write(data[: len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")

    rows._fh.write = half_then_full
    with pytest.raises(OSError):
        rows.write(["x" * 50] * len(CSV_COLUMNS))
    rows.close()
    assert (tmp_path / "offsets.csv").read_bytes() == good
    assert rows.rows == 1


def test_offsets_csv_capped_mid_run_keeps_every_complete_row(drive, tmp_path):
    """A per-file size cap (RLIMIT_FSIZE: EFBIG, a real kernel refusal) hits offsets.csv after ~18 of its 30 rows
    (a row is ~160 bytes; the whole CSV ~5 kB, so the cap stays well inside it whatever the digits)."""
    out = tmp_path / "run"
    cap = 3000

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (cap, cap))

    cmd = [sys.executable, "-m", "cropline", *_offset_args(drive, out, "--no-video")]
    res = subprocess.run(cmd, capture_output=True, text=True, preexec_fn=limit, timeout=300,
                         env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr and "internal error" not in res.stderr
    rows = _rows(out / "offsets.csv")
    assert rows[0] == list(CSV_COLUMNS)
    assert all(len(r) == len(CSV_COLUMNS) for r in rows), "a half-written row"
    n = len(rows) - 1
    assert 5 < n < 30  # stopped early, at the cap
    assert (out / "offsets.csv").stat().st_size <= cap
    assert f"stopped after {n} frames: cannot write offsets.csv: File too large" in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == n
    assert any("cannot write offsets.csv" in w for w in summary["warnings"])


def test_annotated_video_gives_way_to_the_offsets_on_a_filling_disk(drive, tmp_path, monkeypatch):
    free = iter([1e12])  # room at the start, then nearly full when it is looked at next (frame 9: see the module)

    monkeypatch.setattr(run_module, "free_bytes", lambda _folder: next(free, 1e6))
    res = CliRunner().invoke(cli, _offset_args(drive, tmp_path / "late"))
    assert res.exit_code == 0, res.output
    assert "annotated video stopped after frame" in res.output
    assert len(_rows(tmp_path / "late" / "offsets.csv")) - 1 == 30  # every frame's offset
    from cropline.fileio import decoded_frame_count

    assert 0 < decoded_frame_count(tmp_path / "late" / "annotated.mp4") < 30

    monkeypatch.setattr(run_module, "free_bytes", lambda _folder: 1e6)
    res = CliRunner().invoke(cli, _offset_args(drive, tmp_path / "early"))
    assert res.exit_code == 0, res.output
    assert "no annotated video: 1.0 MB free" in res.output
    assert not (tmp_path / "early" / "annotated.mp4").exists()
    assert len(_rows(tmp_path / "early" / "offsets.csv")) - 1 == 30


@pytest.mark.parametrize(("code", "text"), [(errno.ENOSPC, "No space left on device"),
                                            (errno.EROFS, "Read-only file system"),
                                            (errno.EACCES, "Permission denied")])
def test_the_machine_refusing_a_write_is_one_line_not_an_internal_error(drive, tmp_path, monkeypatch, code, text):
    def refuse(*_a, **_k):
        raise OSError(code, text, str(tmp_path / "run" / "offsets.csv"))

    monkeypatch.setattr(run_module, "run_offset", refuse)
    res = CliRunner().invoke(cli, _offset_args(drive, tmp_path / "run"))
    assert res.exit_code == 1
    assert res.output.strip().splitlines()[-1] == f"Error: {text}: {tmp_path / 'run' / 'offsets.csv'}"
    assert "internal error" not in res.output


def test_other_os_errors_stay_internal_errors(drive, tmp_path, monkeypatch):
    def broken(*_a, **_k):
        raise OSError(errno.ENOTCONN, "Transport endpoint is not connected")

    monkeypatch.setattr(run_module, "run_offset", broken)
    res = CliRunner().invoke(cli, _offset_args(drive, tmp_path / "run"))
    assert res.exit_code == 70
    assert "internal error" in res.output and "please report it" in res.output


def _short_synth(out: Path):
    return CliRunner().invoke(cli, ["synth", "video", "--out", str(out), "--duration-s", "0.5", "--no-progress"])


def test_a_drive_video_cut_short_is_not_passed_off_as_the_drive(tmp_path, monkeypatch):
    from cropline.synth import drive as drive_module

    monkeypatch.setattr(drive_module, "decoded_frame_count", lambda _path: 3)
    res = _short_synth(tmp_path / "d")
    assert res.exit_code == 1
    assert "the video holds 3 of 15 frames (is the disk full?" in res.output
    assert list(tmp_path.iterdir()) == []  # neither the drive nor its temporary folder


def test_no_video_writer_on_a_disk_without_room(tmp_path, monkeypatch):
    from cropline import fileio

    monkeypatch.setattr(fileio, "free_bytes", lambda _folder: 1e5)
    res = _short_synth(tmp_path / "d")
    assert res.exit_code == 1
    assert "only 0.1 MB free on the disk: no room for a video" in res.output
    assert "FFMPEG" not in res.output


@pytest.fixture()
def tiny_disk(tmp_path):
    """A 12 kB tmpfs (root only, and only where mounting is allowed: skipped elsewhere)."""
    mount = tmp_path / "tiny"
    mount.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=12k", "tmpfs", str(mount)], capture_output=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.decode().strip()}")
    yield mount
    subprocess.run(["umount", str(mount)], check=False)


def test_a_really_full_disk(drive, tiny_disk):
    out = tiny_disk / "run"
    res = subprocess.run([sys.executable, "-m", "cropline", *_offset_args(drive, out)], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr and "internal error" not in res.stderr
    line = res.stderr.strip().splitlines()[-1]
    assert line.startswith(f"Error: {out}: ") and "No space left on device" in line
    rows = _rows(out / "offsets.csv")
    assert all(len(r) == len(CSV_COLUMNS) for r in rows)
    assert f"offsets.csv holds {len(rows) - 1} frames, every row complete" in line
    assert not (out / "annotated.mp4").exists() and not (out / "offset_plot.png").exists()
