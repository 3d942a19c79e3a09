"""Frame sources: implausible frame rates are replaced (and said so), times increase, nothing blocks forever."""

from __future__ import annotations

import math
import os
import socket
import stat
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from cropline import sources
from cropline.errors import InputError
from cropline.sources import DEFAULT_FPS, ImageFolderSource, VideoFileSource, check_openable, open_source


def _frame(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (64, 80, 3), np.uint8)


def _video(path: Path, fps: float = 30.0, fourcc: str = "MJPG", n: int = 5) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (80, 64))
    assert writer.isOpened(), f"cv2 refused to write {fourcc} at {fps} fps"
    for i in range(n):
        writer.write(_frame(i))
    writer.release()
    return path


def _within(seconds: float, fn, *args, **kwargs):
    """Run ``fn`` in a thread; fail (instead of hanging the suite) if it takes longer than ``seconds``."""
    box: dict = {}

    def target() -> None:
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            box["error"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"{fn.__name__} still running after {seconds} s: it blocks"
    if "error" in box:
        raise box["error"]
    return box.get("value")


class _FpsCapture:
    """cv2.VideoCapture whose container reports ``FPS`` (patched in: cv2 will not write such files)."""

    FPS: float = math.nan
    _real = cv2.VideoCapture

    def __init__(self, *args) -> None:
        self._cap = self._real(*args)

    def get(self, prop: int) -> float:
        return self.FPS if prop == cv2.CAP_PROP_FPS else self._cap.get(prop)

    def __getattr__(self, name: str):
        return getattr(self._cap, name)


@pytest.mark.parametrize("fps", [1e-10, 0.0, math.nan, math.inf, -30.0, 100_000.0, 1000.5, 0.99])
def test_absurd_metadata_fps_is_replaced_and_warned(tmp_path: Path, monkeypatch, fps: float) -> None:
    video = _video(tmp_path / "v.avi")
    monkeypatch.setattr(_FpsCapture, "FPS", fps)
    monkeypatch.setattr(sources.cv2, "VideoCapture", _FpsCapture)
    src = open_source(str(video))
    assert src.fps == DEFAULT_FPS
    assert len(src.warnings) == 1 and "plausible" in src.warnings[0] and "default" in src.warnings[0]
    times = [f.time_s for f in src]
    assert times == pytest.approx([i / DEFAULT_FPS for i in range(5)])
    given = open_source(str(video), fps=12.5)  # --fps wins, and the warning says so
    assert given.fps == 12.5 and "--fps" in given.warnings[0]


@pytest.mark.parametrize("fps", [1.0, 25.0, 1000.0])
def test_plausible_metadata_fps_is_used(tmp_path: Path, monkeypatch, fps: float) -> None:
    video = _video(tmp_path / "v.avi")
    monkeypatch.setattr(_FpsCapture, "FPS", fps)
    monkeypatch.setattr(sources.cv2, "VideoCapture", _FpsCapture)
    src = open_source(str(video))
    assert src.fps == fps and src.warnings == []


def test_a_real_5000_fps_file(tmp_path: Path) -> None:
    try:
        video = _video(tmp_path / "fast.mp4", fps=5000, fourcc="mp4v")
    except AssertionError:
        pytest.skip("this OpenCV build does not write 5000 fps mp4v")
    if abs(cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FPS) - 5000) > 1:
        pytest.skip("the container did not keep 5000 fps")
    src = open_source(str(video))
    assert src.fps == DEFAULT_FPS and src.warnings
    times = [f.time_s for f in src]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))


@pytest.mark.parametrize("fps", [0.0, -1.0, math.nan, math.inf, 1e6, "fast"])
def test_a_given_fps_out_of_range_is_an_input_error(tmp_path: Path, fps) -> None:
    video = _video(tmp_path / "v.avi")
    with pytest.raises(InputError, match="fps|frame rate"):
        open_source(str(video), fps=fps)
    with pytest.raises(InputError):
        VideoFileSource(video, fps=fps)


def test_live_clock_is_strictly_increasing() -> None:
    class Live(sources.FrameSource):
        fps = 10.0
        description = "live"

    src = Live()
    clock = sources._FrameClock(src)
    raw = [0.0, 0.1, math.nan, 0.05, 0.3, math.inf, 0.3, 5.0]
    times = [clock(t) for t in raw]
    assert all(math.isfinite(t) for t in times)
    assert all(b > a for a, b in zip(times, times[1:], strict=False))
    assert times[-1] == 5.0  # a forward jump (a stalled camera) is kept
    assert clock.fixed == 5 and len(src.warnings) == 1  # nan, 0.05, 0.3 (not after 0.3), inf, 0.3


def test_fifo_is_refused_at_once(tmp_path: Path) -> None:
    fifo = tmp_path / "stream.mp4"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="FIFO"):
        _within(10, open_source, str(fifo))
    with pytest.raises(InputError, match="FIFO"):
        _within(10, VideoFileSource, fifo)
    link = tmp_path / "link.mp4"
    link.symlink_to(fifo)
    with pytest.raises(InputError, match="FIFO"):
        _within(10, open_source, str(link))


def test_socket_and_device_nodes_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "s.sock"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        server.bind(str(path))
        with pytest.raises(InputError, match="socket"):
            _within(10, open_source, str(path))
    finally:
        server.close()
    for dev in ("/dev/null", "/dev/zero"):
        if os.path.exists(dev):
            with pytest.raises(InputError, match="character device"):
                _within(10, open_source, dev)


def test_image_folder_skips_a_fifo(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "0000.png"), _frame())
    os.mkfifo(tmp_path / "0001.png")
    src = _within(10, ImageFolderSource, tmp_path)
    frames = _within(10, list, src)
    assert len(frames) == 1 and frames[0].image_bgr is not None


def test_video_device_paths_open_as_cameras(monkeypatch) -> None:
    real_stat = os.stat

    def fake_stat(path, *args, **kwargs):
        if str(path) in ("/dev/video7", "/dev/ttyS9"):
            return os.stat_result((stat.S_IFCHR | 0o660, 0, 0, 1, 0, 0, 0, 0, 0, 0))
        return real_stat(path, *args, **kwargs)

    opened = []

    class FakeCamera:
        def __init__(self, index, fps=None, max_frames=None) -> None:
            opened.append(index)

    monkeypatch.setattr(sources.os, "stat", fake_stat)
    monkeypatch.setattr(sources, "CameraSource", FakeCamera)
    assert check_openable(Path("/dev/video7")) == "camera"
    assert isinstance(open_source("/dev/video7"), FakeCamera) and opened == ["/dev/video7"]
    with pytest.raises(InputError, match="character device"):
        open_source("/dev/ttyS9")
    with pytest.raises(InputError, match="camera device"):
        VideoFileSource(Path("/dev/video7"))


def test_missing_file_is_still_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such video file"):
        open_source(str(tmp_path / "nope.mp4"))
