"""Kill tests: `cropline offset` keeps every frame it processed when it is killed, and says it was interrupted.

A real subprocess is stopped mid-run with SIGTERM (finishes the folder, exits 143), two SIGINTs (aborts at once,
exits 130, the CSV is on disk) and SIGKILL (nothing runs; the flushed CSV and the "incomplete" marker remain);
then the partial folder is read and replaced by a rerun with --force.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from cropline.fileio import MARKER, output_complete

FRAMES = 400


@pytest.fixture(scope="module")
def long_video(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("kill") / "long.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (320, 240))
    rng = np.random.default_rng(1)
    for i in range(FRAMES):
        img = np.full((240, 320, 3), (60, 90, 120), np.uint8)
        for col in (80, 160, 240):
            for v in range(10 + (3 * i) % 30, 240, 30):
                cv2.circle(img, (col + int(0.25 * (v - 120)) + int(rng.integers(-2, 3)), v), 3 + v // 50,
                           (40, 170, 60), -1)
        writer.write(img)
    writer.release()
    return path


def _rows(csv_path: Path) -> list[dict]:
    if not csv_path.exists():
        return []
    with open(csv_path, newline="") as fh:
        return list(csv.DictReader(fh))


def _start(video: Path, out: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "cropline", "offset", str(video), "--out", str(out), "--quiet",
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)


def _wait_rows(csv_path: Path, n: int, proc: subprocess.Popen, timeout_s: float = 120.0) -> int:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        rows = len(_rows(csv_path))
        if rows >= n:
            return rows
        if proc.poll() is not None:
            pytest.fail(f"finished before {n} frames: {proc.stderr.read()}")
        time.sleep(0.05)
    proc.kill()
    pytest.fail("no progress")


@pytest.mark.slow
def test_sigterm_finishes_the_folder_and_exits_143(long_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _start(long_video, out, "--no-video")
    seen = _wait_rows(out / "offsets.csv", 20, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    rows = _rows(out / "offsets.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted_by"] == "SIGTERM" and summary["complete"] is True
    assert len(rows) == summary["frames"] >= seen  # every processed frame is in the CSV
    assert [int(r["frame"]) for r in rows] == list(range(len(rows)))
    assert "Traceback" not in err and "interrupted by SIGTERM" in err
    assert (out / "offset_plot.png").exists() and output_complete(out) is True


@pytest.mark.slow
def test_double_ctrl_c_aborts_at_once_and_keeps_the_csv(long_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _start(long_video, out)  # with the annotated video
    seen = _wait_rows(out / "offsets.csv", 20, proc)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.1)  # two signals sent back to back coalesce into one
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    rows = _rows(out / "offsets.csv")
    assert len(rows) >= seen and all(r["state"] for r in rows)
    assert "Traceback" not in err


@pytest.mark.slow
def test_sigkill_keeps_every_flushed_frame_and_a_rerun_replaces_it(long_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _start(long_video, out, "--no-video")
    seen = _wait_rows(out / "offsets.csv", 30, proc)
    proc.kill()
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    rows = _rows(out / "offsets.csv")
    assert len(rows) >= seen
    assert all(r["t_total_ms"] for r in rows)  # no half-written last row
    assert output_complete(out) is False and (out / MARKER).exists()
    assert json.loads((out / "summary.json").read_text())["complete"] is False
    # a rerun in the same place: refused without --force, replaces the partial cropline folder with it
    again = subprocess.run([sys.executable, "-m", "cropline", "offset", str(long_video), "--out", str(out), "--quiet",
                            "--no-video", "--max-frames", "5"], capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and "--force" in again.stderr
    again = subprocess.run([sys.executable, "-m", "cropline", "offset", str(long_video), "--out", str(out), "--quiet",
                            "--no-video", "--max-frames", "5", "--force"], capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert len(_rows(out / "offsets.csv")) == 5 and output_complete(out) is True


def test_a_signal_while_the_plot_is_drawn_aborts_after_it() -> None:
    # a Ctrl-C inside the plot's first matplotlib import left a half-initialised extension and the interpreter
    # aborted at exit (SIGABRT, seen once in CI): inside the block the signal only waits
    from cropline.offset.run import _signals_deferred

    reached_end = False
    before = signal.getsignal(signal.SIGINT)  # Python's default, or SIG_IGN in a job started in the background
    with pytest.raises(KeyboardInterrupt) as info:
        with _signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here: it must not raise
            reached_end = True
    assert reached_end and info.value.exit_code == 130
    assert signal.getsignal(signal.SIGINT) is before  # the handler is given back
