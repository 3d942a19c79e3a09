"""Yaw logs for the ground map: known answers from rates and headings, and hostile files named precisely."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.errors import InputError
from cropline.offset.motion import YawRates, read_yaw_log

REPO = Path(__file__).resolve().parents[2]


def _write(tmp_path: Path, text: str, name: str = "yaw.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_gyro_log_gives_the_mean_rate_over_each_interval(tmp_path: Path) -> None:
    """A rate ramp ω(t) = 2t °/s sampled at 100 Hz: the heading is t², so the mean rate over [a, b] is a + b
    (the trapezoid rule is exact for a ramp); the rate sampled at b would be 2b."""
    t = np.arange(0.0, 2.0001, 0.01)
    path = _write(tmp_path, "time_s,yaw_rate_dps\n" + "".join(f"{a:.2f},{2 * a:.4f}\n" for a in t))
    log = read_yaw_log(path)
    assert log.mean_rate_dps(0.5, 0.6) == pytest.approx(1.1, abs=1e-9)
    rates = YawRates(log)
    assert rates(0.0) is None  # no previous frame
    assert rates(1.0) == pytest.approx(1.0) and rates(1.5) == pytest.approx(2.5)
    assert rates(3.0) is None  # beyond the log


def test_a_heading_log_unwraps_and_refuses_jumps(tmp_path: Path) -> None:
    path = _write(tmp_path, "time_s,heading_deg\n0,358\n0.5,359.5\n1.0,1.0\n1.5,2.5\n")
    log = read_yaw_log(path)
    np.testing.assert_allclose(log.heading_deg, [358.0, 359.5, 361.0, 362.5])
    assert log.mean_rate_dps(0.0, 1.5) == pytest.approx(3.0)
    with pytest.raises(InputError, match="jumps 120.0°") as err:
        read_yaw_log(_write(tmp_path, "time_s,heading_deg\n0,0\n1,10\n2,130\n", "jump.csv"))
    assert err.value.line == 4


@pytest.mark.parametrize(("text", "match", "line", "field"), [
    ("", "empty", 1, None),
    ("time,yaw\n0,1\n1,1\n", "expected a header with time_s", 1, None),
    ("time_s,yaw_rate_dps,heading_deg\n0,1,2\n1,1,2\n", "one of yaw_rate_dps, heading_deg", 1, None),
    ("time_s,yaw_rate_dps\n0,1\n", "at least 2 samples", None, "yaw_rate_dps"),
    ("time_s,yaw_rate_dps\n0,1\n0,1\n", "times must increase", 3, "time_s"),
    ("time_s,yaw_rate_dps\n0,1\n1,nan\n", "not a finite number", 3, "yaw_rate_dps"),
    ("time_s,yaw_rate_dps\n0,1\n1,abc\n", "not a number", 3, "yaw_rate_dps"),
    ("time_s,yaw_rate_dps\n0,1\n1,5000\n", "outside ±360", 3, "yaw_rate_dps"),
    ("time_s,yaw_rate_dps\n0,1\n1\n", "expected 2 columns", 3, None),
    ("time_s,yaw_rate_dps\n0,1\ninf,1\n", "not a finite number", 3, "time_s"),
])
def test_hostile_yaw_logs_are_named(tmp_path: Path, text: str, match: str, line: int | None,
                                    field: str | None) -> None:
    with pytest.raises(InputError, match=match) as err:
        read_yaw_log(_write(tmp_path, text))
    assert err.value.line == line and err.value.field == field


def test_binary_yaw_log(tmp_path: Path) -> None:
    path = tmp_path / "yaw.csv"
    path.write_bytes(b"time_s,yaw_rate_dps\n\x00\x01\x02")
    with pytest.raises(InputError, match="not a text CSV"):
        read_yaw_log(path)


def _tiny_video(tmp_path: Path) -> Path:
    """Three flat green 160 × 120 frames: enough for the CLI to open the source, never to track."""
    import cv2

    video = tmp_path / "v.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10, (160, 120))
    for _ in range(3):
        writer.write(np.full((120, 160, 3), (60, 120, 80), np.uint8))
    writer.release()
    return video


def test_offset_cli_refuses_a_yaw_log_without_calibration_or_a_bad_one(tmp_path: Path) -> None:
    """One line, exit 2, nothing written: --yaw-log needs --calib and --speed-kmh, and a bad log fails before any
    frame is read."""
    video = _tiny_video(tmp_path)
    good = _write(tmp_path, "time_s,yaw_rate_dps\n0,0\n1,0\n")
    bad = _write(tmp_path, "time_s,yaw_rate_dps\n0,0\n0,0\n", "bad.csv")
    calib = str(REPO / "calibration" / "d435_paper.yaml")
    cases = [
        (["--yaw-log", str(good), "--speed-kmh", "3"], "needs --calib and --speed-kmh"),
        (["--yaw-log", str(good), "--calib", calib], "needs --calib and --speed-kmh"),
        (["--yaw-log", str(bad), "--calib", calib, "--speed-kmh", "3"], "times must increase"),
        (["--yaw-log", str(good), "--calib", calib, "--speed-kmh", "3", "--ground-map-m", "0"], "--ground-map-m"),
    ]
    for i, (extra, message) in enumerate(cases):
        out = tmp_path / f"out{i}"
        r = CliRunner().invoke(cli, ["offset", str(video), "--out", str(out), "--quiet", "--no-video", *extra])
        assert r.exit_code == 2 and message in r.output, r.output
        assert "Traceback" not in r.output and not out.exists()


def test_a_yaw_stream_gives_the_mean_of_the_held_rates_over_each_interval() -> None:
    """Rates timed on arrival, each held until the next: a constant, a step (the mean over an interval that
    straddles it is the time-weighted one), a silent stream (no rate, not a stale one), and lines that are not
    rates (counted, never raised)."""
    from cropline.offset.motion import YawStream

    stream = YawStream(max_gap_s=0.25)
    for k in range(100):  # 2 °/s at 100 Hz over [0, 1), then 4 °/s over [1, 1.5)
        stream.feed(f"{2.0 if k < 50 else 4.0}\n", arrival_s=0.01 * k * 2 if k < 50 else 1.0 + 0.01 * (k - 50))
    assert stream.mean_rate_dps(0.2, 0.5) == pytest.approx(2.0)
    assert stream.mean_rate_dps(0.9, 1.1) == pytest.approx(3.0)  # half at 2, half at 4 (held from 1.0)
    assert stream.mean_rate_dps(-0.5, 0.1) is None  # before the first rate
    assert stream.mean_rate_dps(1.4, 1.9) is None  # the stream went silent at 1.49
    assert stream.mean_rate_dps(0.5, 0.5) is None
    stream.feed([b"abc", b"nan", b"1e9", b"\xff\xfe", b"  ", b"-1.5"], arrival_s=1.5)
    assert stream.stats.rejected == 4 and stream.stats.lines == 101
    assert stream.mean_rate_dps(1.45, 1.55) == pytest.approx(0.5 * 4.0 + 0.5 * -1.5)
    # frame by frame on the capture clock: the first frame has no previous one; a silent interval is counted
    assert stream(0.0, capture_s=0.1) is None
    assert stream(0.033, capture_s=0.4) == pytest.approx(2.0)
    assert stream(0.066, capture_s=1.9) is None and stream.stats.frames_without_rate == 1


def test_a_yaw_stream_over_udp(tmp_path: Path) -> None:
    """A datagram may hold several lines, and its last needs no newline; the reader thread times them."""
    import socket
    import time

    from cropline.control.transport import open_listener
    from cropline.offset.motion import YawStream

    link = open_listener("udp:127.0.0.1:0", field="--yaw-stream")
    stream = YawStream(link)
    try:
        host, port = link.local_address
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(b"1.5", (host, port))
            tx.sendto(b"2.5\n3.5\n", (host, port))
            tx.sendto(b"bad\n", (host, port))
        deadline = time.monotonic() + 5.0
        while stream.stats.lines + stream.stats.rejected < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert stream.stats.lines == 3 and stream.stats.rejected == 1
    finally:
        stream.close()
        stream.close()  # twice is fine


@pytest.mark.parametrize(("spec", "match"), [("udp:127.0.0.1", "needs HOST:PORT"), ("tcp:1.2.3.4:5", "unknown link"),
                                             ("serial:", "names no port"), ("udp:no.such.host.invalid:5600",
                                                                            "cannot listen")])
def test_a_bad_yaw_stream_spec_is_named(spec: str, match: str) -> None:
    from cropline.control.transport import open_listener

    with pytest.raises(InputError, match=match) as err:
        open_listener(spec, field="--yaw-stream")
    assert err.value.field == "--yaw-stream"


def test_offset_cli_refuses_a_yaw_stream_it_cannot_time(tmp_path: Path) -> None:
    """One line, exit 2, nothing written: a stream needs a live source, --calib and --speed-kmh, and not a log
    beside it; a bad link is named."""
    video = _tiny_video(tmp_path)
    log = _write(tmp_path, "time_s,yaw_rate_dps\n0,0\n1,0\n")
    calib = str(REPO / "calibration" / "d435_paper.yaml")
    ok = ["--calib", calib, "--speed-kmh", "3"]
    cases = [
        (["--yaw-stream", "udp:127.0.0.1:0", *ok], "needs a live source"),
        (["--yaw-stream", "udp:127.0.0.1:0", "--play-live", "10"], "needs --calib and --speed-kmh"),
        (["--yaw-stream", "udp:127.0.0.1:0", "--yaw-log", str(log), *ok], "give one"),
        (["--yaw-stream", "udp:127.0.0.1", "--play-live", "10", *ok], "--yaw-stream"),
    ]
    for i, (extra, message) in enumerate(cases):
        out = tmp_path / f"out{i}"
        r = CliRunner().invoke(cli, ["offset", str(video), "--out", str(out), "--quiet", "--no-video", *extra])
        assert r.exit_code == 2 and message in r.output, r.output
        assert "Traceback" not in r.output and not out.exists()
