"""The cab display's server: the page and its endpoints during a run, and a slow viewer never slows the pipeline."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.errors import InputError
from cropline.offset.run import CSV_COLUMNS
from cropline.record.cab import CabDisplay


def _get(url: str, timeout: float = 10.0) -> tuple[int, dict, bytes]:
    with urllib.request.urlopen(url, timeout=timeout) as resp:
        return resp.status, dict(resp.headers), resp.read()


def _serve(drive: Path, run: Path, *extra: str) -> tuple[subprocess.Popen, str]:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", "from cropline.cli import main; main()", "offset",
                             str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"), "--out", str(run),
                             "--quiet", "--no-video", "--speed-kmh", "2", "--serve", "127.0.0.1:0", *extra],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:
        m = re.search(r"cab display: (http://\S+)", line)
        if m:
            return proc, m.group(1)
    proc.kill()
    raise AssertionError("no cab display address printed")


def test_page_records_and_frames_during_a_run(drive: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    proc, url = _serve(drive, run, "--play-live", "3")
    try:
        status, headers, page = _get(url)
        assert status == 200 and b'id="gauge"' in page and headers["Content-Type"].startswith("text/html")
        cfg = json.loads(_get(url + "config.json")[2])
        assert cfg["safe_band_mm"] == 20.0 and cfg["history_s"] == 30.0
        status, headers, jpeg = _get(url + "frame.jpg?after=0")
        assert status == 200 and int(headers["X-Frame-Index"]) >= 0
        img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (480, 640, 3)
        seen: dict[int, dict] = {}
        after = 0
        while proc.poll() is None:
            body = json.loads(_get(url + f"records?after={after}")[2])
            for r in body["records"]:
                seen[r["frame"]] = r
            after = body["run"]["seq"]
            assert body["run"]["speed_kmh"] == pytest.approx(2.0)
            assert body["run"]["handoff"] is None  # no --send
            if body["run"]["status"] == "finished":
                break
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and len(seen) >= 2
    rows = {int(r["frame"]): r for r in csv.DictReader(open(run / "offsets.csv"))}
    for frame, rec in seen.items():
        assert rec["offset_text"] == rows[frame]["offset_mm"] and rec["state"] == rows[frame]["state"]


def _row(i: int) -> dict:
    row = dict.fromkeys(CSV_COLUMNS, "")
    row.update(frame=str(i), time_s=f"{i / 30:.4f}", offset_mm=f"{i * 0.5:.2f}", state="tracking", status="ok",
               plants="10", rows="5", t_total_ms="20.000")
    return row


def test_a_slow_viewer_gets_fewer_frames_and_never_blocks_the_pipeline(monkeypatch) -> None:
    cab = CabDisplay("127.0.0.1", 0)
    monkeypatch.setattr(cab, "_encode", lambda image, result: (time.sleep(0.3), b"jpeg")[1])
    got: list[int] = []
    stop = threading.Event()

    def viewer() -> None:
        after = 0
        while not stop.is_set():
            status, headers, _ = _get(cab.url + f"frame.jpg?after={after}")
            if status == 200:
                after = int(headers["X-Seq"])
                got.append(int(headers["X-Frame-Index"]))

    try:
        cab.start({"config": {"speed_mps": 1.0}, "camera": None, "source": "test", "fps": 30.0})
        t = threading.Thread(target=viewer, daemon=True)
        t.start()
        image = np.zeros((48, 64, 3), np.uint8)
        calls = []
        for i in range(60):
            t0 = time.perf_counter()
            cab.frame(image, SimpleNamespace(index=i), _row(i))
            calls.append(time.perf_counter() - t0)
            time.sleep(1 / 30)
        stop.set()
        t.join(5)
    finally:
        cab.stop()
    assert max(calls) < 0.05, f"frame() took up to {max(calls) * 1000:.1f} ms"  # never waits for the encoder
    assert 1 <= len(got) < 20 and got == sorted(got)  # the viewer skipped frames, newest first


def test_serving_beyond_loopback_needs_the_public_flag(drive: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="serve-public"):
        CabDisplay("0.0.0.0", 0)
    cab = CabDisplay("0.0.0.0", 0, public=True)
    cab.stop()
    args = ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"), "--quiet", "--no-video",
            "--max-frames", "1"]
    refused = CliRunner().invoke(cli, [*args, "--out", str(tmp_path / "a"), "--serve", "0.0.0.0:0"])
    assert refused.exit_code != 0 and "--serve-public" in refused.output
    allowed = CliRunner().invoke(cli, [*args, "--out", str(tmp_path / "b"), "--serve", "0.0.0.0:0",
                                       "--serve-public"])
    assert allowed.exit_code == 0, allowed.output
    assert "without authentication" in allowed.output


def test_records_carry_the_hand_off_status() -> None:
    stats = {"sent": 3, "dropped": 1, "do_not_act": 0, "reconnects": 0, "link": "udp:10.0.0.5:5005",
             "last_error": "", "invalid_fields": {}}
    cab = CabDisplay("127.0.0.1", 0, handoff_stats=lambda: stats)
    try:
        cab.start({"config": {}, "camera": None})
        cab.frame(None, SimpleNamespace(index=0), _row(0))
        body = json.loads(_get(cab.url + "records?after=0")[2])
    finally:
        cab.stop()
    assert body["run"]["handoff"]["sent"] == 3 and body["run"]["handoff"]["link"] == "udp:10.0.0.5:5005"
    assert body["records"][0]["frame"] == 0 and body["run"]["speed_kmh"] is None


def test_the_end_of_a_run_lets_a_viewers_last_poll_finish(monkeypatch) -> None:
    # the handler threads are daemons: a poll still being answered when the run ended was cut by the exit
    # (ConnectionResetError in the browser test) instead of reading that the run had finished
    cab = CabDisplay("127.0.0.1", 0)
    answer = cab.records_since

    def slow_answer(after: int) -> dict:
        body = answer(after)
        time.sleep(1.0)  # a slow answer: longer than the server's shutdown takes
        answered.append(time.monotonic())
        return body

    monkeypatch.setattr(cab, "records_since", slow_answer)
    got: dict = {}
    answered: list[float] = []

    def viewer() -> None:
        got["body"] = json.loads(_get(cab.url + "records?after=1")[2])

    cab.start({"config": {}, "camera": None})
    cab.frame(None, SimpleNamespace(index=0), _row(0))
    t = threading.Thread(target=viewer, daemon=True)
    t.start()
    deadline = time.monotonic() + 5
    while cab._in_flight == 0 and time.monotonic() < deadline:  # the poll is being answered (waiting for news)
        time.sleep(0.01)
    cab.close(SimpleNamespace(extra={}))
    closed = time.monotonic()
    t.join(5)
    assert got["body"]["run"]["status"] == "finished"
    assert answered and answered[0] <= closed  # answered before close() returned
