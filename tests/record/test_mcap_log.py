"""`cropline offset --log run.mcap`: the channels, read back three ways, and a killed run's file."""

from __future__ import annotations

import base64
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
from click.testing import CliRunner

from cropline.cli import cli

mcap = pytest.importorskip("mcap")

from cropline.record.mcap_log import read_offsets_mcap, scan_mcap  # noqa: E402
from cropline.record.messages import SCHEMAS  # noqa: E402

FRAMES = 8  # the drive's frames (conftest.py)


def _check(msg, schema: dict, where: str = "") -> None:
    """Every key of ``msg`` is a property of ``schema`` (recursively), and the required ones are there."""
    if isinstance(msg, dict):
        props = schema.get("properties", {})
        for key, value in msg.items():
            assert key in props, f"{where}.{key} is not a field of {schema.get('title')}"
            _check(value, props[key], f"{where}.{key}")
        for key in schema.get("required", []):
            assert key in msg, f"{where}: {schema.get('title')} requires {key}"
    elif isinstance(msg, list) and "items" in schema:
        for i, item in enumerate(msg):
            _check(item, schema["items"], f"{where}[{i}]")


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _same_numbers(a: dict[str, str], b: dict[str, str]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if key in ("state", "status", "message") or a[key] == "" or b[key] == "":
            assert a[key] == b[key], key
        else:
            assert float(a[key]) == float(b[key]), (key, a[key], b[key])


def test_log_has_the_channels_and_one_offset_per_frame(logged_run) -> None:
    run, log = logged_run
    contents = scan_mcap(log)
    assert contents.complete and not contents.problem
    assert contents.channels == {"/camera/image": "foxglove.CompressedImage",
                                 "/camera/annotations": "foxglove.ImageAnnotations",
                                 "/cropline/offset": "cropline.Offset",
                                 "/camera/calibration": "foxglove.CameraCalibration",
                                 "/tf": "foxglove.FrameTransform"}
    assert contents.counts["/cropline/offset"] == contents.counts["/camera/image"] == FRAMES
    assert contents.counts["/camera/calibration"] == contents.counts["/tf"] == 1
    assert abs(contents.duration_s - (FRAMES - 1) / 10.0) < 1e-6  # message times follow the video's clock
    summary = json.loads((run / "summary.json").read_text())
    assert summary["outputs"]["mcap"] == str(log)


def test_mcap_reader_decodes_every_message_under_its_schema(logged_run) -> None:
    from mcap.reader import make_reader

    _, log = logged_run
    seen = set()
    with open(log, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary().statistics.message_count == 3 * FRAMES + 2
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            msg = json.loads(message.data)
            _check(msg, SCHEMAS[schema.name], channel.topic)
            if channel.topic == "/camera/image" and "/camera/image" not in seen:
                img = cv2.imdecode(np.frombuffer(base64.b64decode(msg["data"]), np.uint8), cv2.IMREAD_COLOR)
                assert img.shape == (480, 640, 3) and msg["format"] == "jpeg"
            if channel.topic == "/camera/annotations":
                kinds = {p["type"] for p in msg["points"]}
                assert {1, 2, 3} <= kinds  # plant points, box polygons, row lines
            seen.add(channel.topic)
    assert len(seen) == 5


def test_offsets_from_the_log_equal_the_csv_and_score_the_same(logged_run, drive) -> None:
    run, log = logged_run
    from_log, from_csv = read_offsets_mcap(log), _csv(run / "offsets.csv")
    assert len(from_log) == len(from_csv) == FRAMES
    for a, b in zip(from_log, from_csv, strict=True):
        _same_numbers(a, b)
    gt = str(drive / "ground_truth.csv")
    by_log = CliRunner().invoke(cli, ["eval", "offset", str(log), gt, "--json"])
    by_csv = CliRunner().invoke(cli, ["eval", "offset", str(run / "offsets.csv"), gt, "--json"])
    assert by_log.exit_code == 0 and by_csv.exit_code == 0, by_log.output + by_csv.output
    assert json.loads(by_log.output) == json.loads(by_csv.output)


def test_replay_prints_channels_and_rebuilds_the_outputs(logged_run, tmp_path: Path) -> None:
    run, log = logged_run
    out = tmp_path / "replayed"
    result = CliRunner().invoke(cli, ["replay", str(log), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "/camera/image" in result.output and "foxglove.CompressedImage" in result.output
    for a, b in zip(_csv(out / "offsets.csv"), _csv(run / "offsets.csv"), strict=True):
        _same_numbers(a, b)
    cap = cv2.VideoCapture(str(out / "annotated.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == FRAMES
    again = CliRunner().invoke(cli, ["replay", str(log), "--out", str(out)])
    assert again.exit_code != 0 and "--force" in again.output


def test_log_every_subsamples_images_not_offsets(drive, tmp_path: Path) -> None:
    log = tmp_path / "sub.mcap"
    result = CliRunner().invoke(cli, ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"),
                                      "--out", str(tmp_path / "run"), "--quiet", "--no-video", "--max-frames", "6",
                                      "--log", str(log), "--log-every", "3", "--log-quality", "40"])
    assert result.exit_code == 0, result.output
    counts = scan_mcap(log).counts
    assert counts["/cropline/offset"] == 6 and counts["/camera/image"] == counts["/camera/annotations"] == 2


def test_log_is_an_output_it_needs_force_and_never_overwrites_an_input(drive, tmp_path: Path) -> None:
    args = ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"), "--quiet", "--no-video",
            "--max-frames", "2"]
    clash = CliRunner().invoke(cli, [*args, "--out", str(tmp_path / "a"), "--log", str(drive / "drive.mp4")])
    assert clash.exit_code != 0 and "input" in clash.output
    log = tmp_path / "x.mcap"
    log.write_bytes(b"old")
    exists = CliRunner().invoke(cli, [*args, "--out", str(tmp_path / "b"), "--log", str(log)])
    assert exists.exit_code != 0 and "--force" in exists.output


def test_a_killed_run_keeps_every_flushed_frame(drive, tmp_path: Path) -> None:
    """SIGKILL mid-run: no summary section, yet the StreamReader-based readers return every frame so far."""
    log, run = tmp_path / "killed.mcap", tmp_path / "run"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", "from cropline.cli import main; main()", "offset",
                             str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"), "--out", str(run),
                             "--quiet", "--no-video", "--play-live", "2", "--log", str(log)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        rows: list = []
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            if log.exists():
                try:
                    rows = read_offsets_mcap(log)
                except Exception:  # noqa: BLE001 - not even the first offset yet
                    rows = []
            if len(rows) >= 2:
                break
        assert proc.poll() is None, "the run ended before it could be killed: " + proc.stderr.read().decode()
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    contents = scan_mcap(log)
    assert not contents.complete and contents.problem  # the file ends where the writer stopped
    rows = read_offsets_mcap(log)
    csv_rows = _csv(run / "offsets.csv")
    assert len(rows) >= 2 and len(csv_rows) - len(rows) in (0, 1)  # the CSV row goes first, then the log
    for a, b in zip(rows, csv_rows, strict=False):
        _same_numbers(a, b)
    replayed = CliRunner().invoke(cli, ["replay", str(log), "--out", str(tmp_path / "replayed")])
    assert replayed.exit_code == 0 and "unfinished" in replayed.output, replayed.output
    assert len(_csv(tmp_path / "replayed" / "offsets.csv")) == len(rows)
    with pytest.raises(Exception):  # noqa: B017, PT011 - mcap's seeking reader needs the footer
        from mcap.reader import make_reader

        with open(log, "rb") as fh:
            list(make_reader(fh).iter_messages())


def test_a_file_that_is_not_mcap_is_one_line(drive, tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a log\n")
    for args in (["eval", "offset", str(bad), str(drive / "ground_truth.csv")], ["replay", str(bad)]):
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 2 and "not an MCAP file" in result.output, result.output
