"""`cropline offset` end to end on a rendered drive: classical detector, ground truth from the renderer."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.eval.offset_eval import evaluate_offset
from cropline.synth.drive import DriveSpec, render_drive
from cropline.synth.field import FieldSpec
from cropline.synth.trajectory import TrajectorySpec


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("drive") / "d"
    spec = DriveSpec(speed_kmh=2.25, duration_s=1.5, fps=30.0, seed=4,
                     trajectory=TrajectorySpec(kinds=("constant", "sine"), initial_mm=-70.0, amplitude_mm=40.0,
                                               period_m=4.0),
                     field=FieldSpec(missing_rate=0.1, weeds_per_m2=2.0, seed=4, length_mm=8000.0))
    render_drive(spec, None, out, progress=False)
    return out


def test_offset_on_rendered_drive(drive: Path, tmp_path: Path) -> None:
    """Every output of a run, each frame's own fit (the ground map is tested below)."""
    run = tmp_path / "run"
    result = CliRunner().invoke(cli, ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"),
                                      "--speed-kmh", "2.25", "--out", str(run), "--quiet", "--no-ground-map"])
    assert result.exit_code == 0, result.output
    for name in ("offsets.csv", "annotated.mp4", "offset_plot.png", "summary.json"):
        assert (run / name).stat().st_size > 0, name
    ev = evaluate_offset(run / "offsets.csv", drive / "ground_truth.csv")
    # the fit takes a spurious curve in a few frames (20–40 mm off); the filter may reject one as an outlier and
    # coast for that frame, but never loses the row
    assert ev.frames_joined == 45 and ev.lost_row_frames <= 1
    assert ev.offset_mm.rmse < 12.0, ev.lines()
    assert ev.heading_deg.rmse < 0.6, ev.lines()
    summary = json.loads((run / "summary.json").read_text())
    assert summary["states"].get("tracking", 0) >= 44 and "lost" not in summary["states"]
    cap = cv2.VideoCapture(str(run / "annotated.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 45
    # the sign convention end to end: the tractor starts 70 mm LEFT of the row → negative offsets
    rows = list(csv.DictReader(open(run / "offsets.csv")))
    assert float(rows[0]["offset_mm"]) < -40


def test_ground_map_from_the_drives_yaw_log(drive: Path, tmp_path: Path) -> None:
    """``--yaw-log drive/yaw.csv`` (the renderer's heading log): plant points that left the view join the fit
    (offsets.csv ``map_points``); the run tracks, and a run with and without the map see the same frames."""
    runs = {}
    for name, extra in (("off", ["--no-ground-map"]),
                        ("on", ["--yaw-log", str(drive / "yaw.csv"), "--ground-map-m", "2"])):
        run = tmp_path / name
        result = CliRunner().invoke(cli, ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"),
                                          "--speed-kmh", "2.25", "--out", str(run), "--quiet", "--no-video", *extra])
        assert result.exit_code == 0, result.output
        runs[name] = (evaluate_offset(run / "offsets.csv", drive / "ground_truth.csv"),
                      [int(r["map_points"]) for r in csv.DictReader(open(run / "offsets.csv"))])
    (ev_off, mapped_off), (ev_on, mapped_on) = runs["off"], runs["on"]
    assert max(mapped_off) == 0 and mapped_on[0] == 0 and max(mapped_on) > 10  # 0.9 m driven: the map fills
    assert ev_on.frames_joined == ev_off.frames_joined == 45 and ev_on.lost_row_frames <= 1
    assert ev_on.offset_mm.rmse < 12.0, ev_on.lines()
    summary = json.loads((tmp_path / "on" / "summary.json").read_text())
    assert summary["config"]["ground_map_m"] == 2.0 and summary["config"]["ground_map_turn"] == "gyro"
    off = json.loads((tmp_path / "off" / "summary.json").read_text())["config"]
    assert off["ground_map_m"] is None and off["ground_map_turn"] is None


def test_ground_map_turned_by_the_plants_is_the_default_with_a_speed(drive: Path, tmp_path: Path) -> None:
    """With --calib and --speed-kmh and no gyro the map still fills: the turn between frames comes from the
    plants both saw. Without a speed there is no map (nothing says how far the ground moved), and a gyro with
    --no-ground-map is a usage error. This drive is the start of a row, 0.94 m: the map holds the few plants
    at the view's near edge, and it costs here (10 mm against 3.6 without it; with the drive's gyro, 9.8);
    it pays in steady state (docs/rows.md, "What the error is made of")."""
    base = ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"), "--quiet", "--no-video"]
    run = tmp_path / "plants"
    result = CliRunner().invoke(cli, [*base, "--speed-kmh", "2.25", "--out", str(run)])
    assert result.exit_code == 0, result.output
    mapped = [int(r["map_points"]) for r in csv.DictReader(open(run / "offsets.csv"))]
    assert mapped[0] == 0 and max(mapped) > 10
    ev = evaluate_offset(run / "offsets.csv", drive / "ground_truth.csv")
    assert ev.frames_joined == 45 and ev.lost_row_frames <= 1 and ev.offset_mm.rmse < 12.0, ev.lines()
    config = json.loads((run / "summary.json").read_text())["config"]
    assert config["ground_map_turn"] == "plants" and config["ground_map_m"] == 6.0
    still = tmp_path / "no_speed"
    assert CliRunner().invoke(cli, [*base, "--out", str(still)]).exit_code == 0
    assert max(int(r["map_points"]) for r in csv.DictReader(open(still / "offsets.csv"))) == 0
    both = CliRunner().invoke(cli, [*base, "--speed-kmh", "2.25", "--out", str(tmp_path / "x"), "--no-ground-map",
                                    "--yaw-log", str(drive / "yaw.csv")])
    assert both.exit_code == 2 and "--no-ground-map" in both.output


def test_ground_map_from_a_live_yaw_stream(drive: Path, tmp_path: Path) -> None:
    """``--yaw-stream udp:...`` with the drive played live: a sender streams the drive's yaw rate (from its
    heading log) at 100 Hz while the frames come; the map fills as with the log, and the summary counts the
    stream's lines."""
    import socket
    import threading
    import time

    from cropline.offset.motion import read_yaw_log

    log = read_yaw_log(drive / "yaw.csv")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:  # a free port (freed again for the run)
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    stop = threading.Event()

    def send() -> None:
        t0 = time.monotonic()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            while not stop.is_set():
                t = (time.monotonic() - t0) % float(log.time_s[-1])
                rate = log.mean_rate_dps(max(t - 0.01, 0.0), t + 0.01) or 0.0
                tx.sendto(f"{rate:.4f}\n".encode(), ("127.0.0.1", port))
                time.sleep(0.01)

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    try:
        run = tmp_path / "live"
        result = CliRunner().invoke(cli, ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"),
                                          "--speed-kmh", "2.25", "--out", str(run), "--quiet", "--no-video",
                                          "--play-live", "30", "--yaw-stream", f"udp:127.0.0.1:{port}",
                                          "--ground-map-m", "2"])
    finally:
        stop.set()
        sender.join(timeout=2)
    assert result.exit_code == 0, result.output
    mapped = [int(r["map_points"]) for r in csv.DictReader(open(run / "offsets.csv"))]
    summary = json.loads((run / "summary.json").read_text())
    assert max(mapped) > 10, mapped
    assert summary["extra"]["yaw_stream"]["lines"] > 50 and summary["config"]["yaw_stream"].startswith("udp:")
    assert summary["states"].get("tracking", 0) >= len(mapped) - 3


def test_reduced_working_resolution_tracks_the_row(drive: Path, tmp_path: Path) -> None:
    """``--work-scale 0.5`` (segment a half-size copy, points on its mask, mapped back) still tracks the drive; with
    a network it is refused with one line (a network's working size is ``--img``)."""
    run = tmp_path / "half"
    result = CliRunner().invoke(cli, ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"),
                                      "--speed-kmh", "2.25", "--work-scale", "0.5", "--out", str(run), "--quiet",
                                      "--no-video", "--no-ground-map"])
    assert result.exit_code == 0, result.output
    ev = evaluate_offset(run / "offsets.csv", drive / "ground_truth.csv")
    # RMSE 2.5 mm here (1.7 at full resolution); two outlier frames coast, none is lost
    assert ev.frames_joined == 45 and ev.lost_row_frames <= 2 and ev.states.get("lost", 0) == 0, ev.lines()
    assert ev.offset_mm.rmse < 8.0, ev.lines()
    assert json.loads((run / "summary.json").read_text())["config"]["work_scale"] == 0.5
    refused = CliRunner().invoke(cli, ["offset", str(drive / "drive.mp4"), "--detector", "forward",
                                       "--work-scale", "0.5", "--out", str(tmp_path / "net")])
    assert refused.exit_code == 2 and "--work-scale" in refused.output, refused.output
    assert refused.output.count("\n") == 1 and not (tmp_path / "net").exists()


def test_bad_frames_are_marked_and_the_run_goes_on(drive: Path, tmp_path: Path) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    cap = cv2.VideoCapture(str(drive / "drive.mp4"))
    for i in range(12):
        ok, img = cap.read()
        assert ok
        cv2.imwrite(str(frames / f"{i:04d}.png"), img)
    cv2.imwrite(str(frames / "0004.png"), np.zeros((480, 640, 3), np.uint8))  # lens cap
    (frames / "0007.png").write_bytes((frames / "0007.png").read_bytes()[:200])  # truncated file
    cv2.imwrite(str(frames / "0009.png"), np.full((480, 640, 3), (90, 110, 120), np.uint8))  # bare soil
    run = tmp_path / "run"
    result = CliRunner().invoke(cli, ["offset", str(frames), "--calib", str(drive / "camera.yaml"), "--fps", "30",
                                      "--out", str(run), "--quiet", "--no-video"])
    assert result.exit_code == 0, result.output
    rows = {int(r["frame"]): r for r in csv.DictReader(open(run / "offsets.csv"))}
    assert len(rows) == 12
    assert rows[4]["status"] == "black_frame" and rows[4]["state"] == "coasting"
    assert rows[7]["status"] == "bad_frame" and "decode" in rows[7]["message"]
    assert rows[9]["status"] == "no_plants"
    assert rows[11]["state"] == "tracking"


def test_force_replaces_previous_run(drive: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"), "--out", str(run),
            "--quiet", "--no-video", "--max-frames", "5"]
    assert CliRunner().invoke(cli, args).exit_code == 0
    assert CliRunner().invoke(cli, args).exit_code == 2
    assert CliRunner().invoke(cli, [*args, "--force"]).exit_code == 0
    assert len((run / "offsets.csv").read_text().splitlines()) == 6
    shutil.rmtree(run)
