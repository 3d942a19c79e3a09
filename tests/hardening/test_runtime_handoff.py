"""The hand-off never raises: unsendable values go out flagged do-not-act, link failures are counted and retried.

And the end-to-end check of the whole runtime path: a 16×16 video and grayscale videos, through the pipeline and
the hand-off over a real UDP socket, decoded on the other side — every frame received says "do not act".
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from cropline.control.protocol import DO_NOT_ACT, OffsetFlags, StreamDecoder
from cropline.control.transport import MemoryTransport, UdpTransport, memory_pair, open_transport
from cropline.detect.base import Detections
from cropline.detect.classical import ClassicalDetector
from cropline.offset.filter import FilterOutput
from cropline.offset.handoff import HandOff, acts_on
from cropline.offset.image_space import ImageSpacePipeline
from cropline.offset.pipeline import FrameResult
from cropline.sources import open_source

DNA = OffsetFlags.INVALID_VALUE | OffsetFlags.LOW_CONFIDENCE


def result(offset: float = 12.0, heading: float = 0.5, confidence: float = 0.9, state: str = "tracking",
           time_s: float = 1.0, latency_ms: float = 20.0, offset_std_mm: float = 5.0) -> FrameResult:
    out = FilterOutput(state, offset, heading, offset_std_mm, confidence, True, "ok")
    return FrameResult(0, time_s, "ok", Detections.empty(("maize",)), None, None, None, out, None,
                       {"detect": latency_ms})


def sent(handoff: HandOff, controller: MemoryTransport, res) -> list:
    assert handoff(res) is True
    msgs = controller.receive()
    assert len(msgs) == 1
    return msgs


def test_a_good_frame_goes_out_actionable() -> None:
    host, ctrl = memory_pair()
    h = HandOff(host, speed_mps=0.6)
    (msg,) = sent(h, ctrl, result())
    assert not msg.holds and msg.offset_mm == pytest.approx(12.0) and h.invalid_values == 0
    (msg,) = sent(h, ctrl, result(heading=math.nan))  # image-space mode: no heading, still actionable
    assert not msg.holds and msg.flags & OffsetFlags.HEADING_INVALID
    assert h.stats()["do_not_act"] == 0 and h.stats()["sent"] == 2


@pytest.mark.parametrize(("std_mm", "holds"), [(5.0, False), (25.0, False), (25.5, True), (58.0, True),
                                               (math.nan, True), (math.inf, True)])
def test_a_confident_frame_with_a_large_stated_error_is_not_acted_on(std_mm: float, holds: bool) -> None:
    """A curved first frame of the look sweep went out at confidence 0.8 with a stated 58 mm, 124 mm off:
    confidence is the evidence behind the fit, the stated error how far the offset may be off."""
    host, ctrl = memory_pair()
    h = HandOff(host, speed_mps=0.6)
    (msg,) = sent(h, ctrl, result(confidence=0.8, offset_std_mm=std_mm))
    assert msg.holds is holds and bool(msg.flags & OffsetFlags.LOW_CONFIDENCE) is holds
    assert h.invalid_values == 0 and h.stats()["do_not_act"] == int(holds)
    assert acts_on("tracking", 0.8, std_mm) is not holds
    assert not acts_on("coasting", 0.8, 5.0) and not acts_on("tracking", 0.1, 5.0) and not acts_on("tracking", None, 5.0)


@pytest.mark.parametrize(("field", "kwargs"), [
    ("offset_mm", {"offset": math.inf}), ("offset_mm", {"offset": -math.inf}), ("offset_mm", {"offset": 3e6}),
    ("offset_mm", {"offset": -2_000_001.0}),
    ("heading_deg", {"heading": math.inf}), ("heading_deg", {"heading": -1e9}), ("heading_deg", {"heading": 95.0}),
    ("confidence", {"confidence": math.nan}), ("confidence", {"confidence": math.inf}),
    ("confidence", {"confidence": -0.5}), ("confidence", {"confidence": 1.5}),
    ("timestamp_s", {"time_s": math.nan}), ("timestamp_s", {"time_s": math.inf}), ("timestamp_s", {"time_s": -1.0}),
    ("timestamp_s", {"time_s": 1e20}),
])
def test_unsendable_frame_values_go_out_do_not_act(field: str, kwargs: dict) -> None:
    host, ctrl = memory_pair()
    h = HandOff(host, speed_mps=0.6)
    (msg,) = sent(h, ctrl, result(**kwargs))
    assert msg.holds and (msg.flags & DNA) == DNA
    assert h.invalid_values == 1 and field in h.last_invalid_reason and h.invalid_fields[field] == 1
    assert h.stats()["do_not_act"] == 1 and h.stats()["encode_errors"] == 0


@pytest.mark.parametrize("speed", [-1.0, math.inf, 100.0, -math.inf])
def test_unsendable_speed_goes_out_do_not_act(speed: float) -> None:
    host, ctrl = memory_pair()
    h = HandOff(host, speed_mps=speed)
    (msg,) = sent(h, ctrl, result())
    assert msg.holds and (msg.flags & DNA) == DNA and "speed_mps" in h.last_invalid_reason
    assert math.isnan(msg.speed_mps)


@pytest.mark.parametrize(("speed", "latency_ms"), [(1e-4, 20.0), (0.6, math.nan), (0.6, -5e4), (math.nan, 20.0)])
def test_unsendable_apply_delay_goes_out_do_not_act(speed: float, latency_ms: float) -> None:
    host, ctrl = memory_pair()
    h = HandOff(host, speed_mps=speed, delay_compensation=True, view_lookahead_mm=6330.0)
    (msg,) = sent(h, ctrl, result(latency_ms=latency_ms))
    assert msg.holds and (msg.flags & DNA) == DNA and 0.0 <= msg.apply_delay_s <= 65.534


def test_delay_compensation_without_a_heading_does_not_send_a_wrong_offset() -> None:
    host, ctrl = memory_pair()
    h = HandOff(host, speed_mps=0.6, delay_compensation=True, view_lookahead_mm=6330.0)
    (msg,) = sent(h, ctrl, result(heading=math.nan))
    assert msg.holds and "heading_deg" in h.last_invalid_reason
    h0 = HandOff(memory_pair()[0], speed_mps=0.6, delay_compensation=True, view_lookahead_mm=0.0)
    assert not h0.message(result(heading=math.nan)).holds  # nothing to shift: the offset is valid as is


@pytest.mark.parametrize("res", [None, "garbage", object(), result(offset="12"), result(state=None)])
def test_garbage_results_never_raise(res) -> None:
    host, ctrl = memory_pair()
    h = HandOff(host)
    assert h(res) is True
    (msg,) = ctrl.receive()
    assert msg.holds


class Raising(MemoryTransport):
    """A link whose writes raise (a serial adapter pulled out mid-write) until ``healthy`` is set."""

    def __init__(self, exc: BaseException) -> None:
        super().__init__()
        self.exc, self.healthy, self.reconnect_calls = exc, False, 0

    def send_frame(self, frame: bytes) -> bool:
        if not self.healthy:
            raise self.exc
        return super().send_frame(frame)

    def reconnect(self) -> bool:
        self.reconnect_calls += 1
        return self.healthy


@pytest.mark.parametrize("exc", [OSError(5, "Input/output error"), BrokenPipeError(), RuntimeError("driver")])
def test_transport_errors_are_counted_not_raised(exc: BaseException) -> None:
    link = Raising(exc)
    h = HandOff(link, reconnect_interval_s=0.0)
    assert h(result()) is False and h(result()) is False
    s = h.stats()
    assert s["dropped"] == 2 and s["send_errors"] == 2 and s["sent"] == 0
    assert s["reconnect_attempts"] == 1 and s["reconnects"] == 0 and type(exc).__name__ in s["last_error"]
    link.healthy = True
    assert h(result()) is True
    s = h.stats()
    assert s["sent"] == 1 and s["reconnects"] == 1 and s["reconnect_attempts"] == 2
    json.dumps(s)  # goes into summary.json as is


def test_reconnects_are_bounded() -> None:
    link = Raising(OSError("gone"))
    h = HandOff(link, reconnect_interval_s=60.0)
    for _ in range(20):
        assert h(result()) is False
    assert link.reconnect_calls == 1 and h.stats()["dropped"] == 20  # first retry at once, then every 60 s


def test_unplugged_memory_link_drops_then_recovers() -> None:
    host, ctrl = memory_pair()
    h = HandOff(host, reconnect_interval_s=0.0)
    host.unplug()
    assert h(result()) is False and h.stats()["dropped"] == 1
    host.plug()
    assert h(result()) is True and len(ctrl.receive()) == 1 and h.stats()["reconnects"] == 1


def test_udp_socket_closed_under_the_handoff_reconnects() -> None:
    listener = UdpTransport.listen("127.0.0.1", 0)
    tx = open_transport(f"udp:127.0.0.1:{listener.local_address[1]}")
    try:
        h = HandOff(tx, reconnect_interval_s=0.0)
        tx._sock.close()  # the descriptor vanished (what a crashed network stack looks like)
        assert h(result()) is False
        assert h(result()) is True
        assert h.stats()["reconnects"] == 1 and len(_receive(listener, 1)) == 1
    finally:
        tx.close()
        listener.close()


# -- end to end: unmeasurable videos through the pipeline and a real UDP link --------------------------------


class Hallucinating:
    """A detector that sees three rows of plants in any image: the worst case the frame checks must stop."""

    names = ("maize",)

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        h, w = image_bgr.shape[:2]
        v = np.linspace(0.3 * h, 0.95 * h, 12)
        centres = np.array([(w / 2 + k * w / 4, vv) for k in (-1, 0, 1) for vv in v])
        r = max(w, h) * 0.01
        return Detections(np.column_stack((centres - r, centres + r)), np.full(36, 0.9), np.zeros(36, dtype=np.int64))


def _field_frame(seed: int) -> np.ndarray:
    img = np.clip(np.random.default_rng(seed).normal((60, 90, 120), 6, (480, 640, 3)), 0, 255).astype(np.uint8)
    for k in range(-3, 4):
        ub = 340 + 230 * k
        for z in np.arange(0, 1, 0.045):
            s = 1 / (1 + 4 * z)
            cv2.circle(img, (int(320 + (ub - 320) * s), int(-150 + 630 * s)), max(2, int(14 * s)), (40, 150, 50), -1)
    return img


def _write(path: Path, frames: list[np.ndarray], color: bool = True) -> Path:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (w, h), isColor=color)
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def _receive(listener: UdpTransport, n: int, timeout_s: float = 5.0) -> list:
    got: list = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        got += listener.receive(0.05)
    return got


def _run_over_udp(video: Path, detector) -> tuple[list, HandOff, int]:
    listener = UdpTransport.listen("127.0.0.1", 0)
    tx = open_transport(f"udp:127.0.0.1:{listener.local_address[1]}")
    try:
        handoff = HandOff(tx, speed_mps=0.6)
        pipe = ImageSpacePipeline(detector)
        src = open_source(str(video))
        n = 0
        for frame in src:
            handoff(pipe.process(frame.image_bgr, frame.time_s, frame.index, frame.decode_ms, frame.error))
            n += 1
        src.close()
        # decode with a fresh decoder from the raw datagrams too, as the firmware would
        received = _receive(listener, n)
    finally:
        tx.close()
        listener.close()
    return received, handoff, n


N_FRAMES = 8


@pytest.mark.parametrize("kind", ["tiny", "gray-writer", "colourless-bgr"])
@pytest.mark.parametrize("detector", [Hallucinating, ClassicalDetector])
def test_unmeasurable_videos_only_ever_send_do_not_act(tmp_path: Path, kind: str, detector) -> None:
    frames = [_field_frame(i) for i in range(N_FRAMES)]
    if kind == "tiny":
        video = _write(tmp_path / "v.avi", [cv2.resize(f, (16, 16), interpolation=cv2.INTER_AREA) for f in frames])
    elif kind == "gray-writer":
        video = _write(tmp_path / "v.avi", [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames], color=False)
    else:
        grey = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]
        video = _write(tmp_path / "v.avi", [np.repeat(g[..., None], 3, axis=2) for g in grey])
    received, handoff, n = _run_over_udp(video, detector())
    assert n == N_FRAMES and len(received) == N_FRAMES, handoff.stats()
    for msg in received:
        assert msg.holds and msg.flags & (OffsetFlags.ROW_LOST | OffsetFlags.LOW_CONFIDENCE), msg
        assert msg.flags & DO_NOT_ACT
    s = handoff.stats()
    assert s["sent"] == s["do_not_act"] == N_FRAMES and s["dropped"] == 0


def test_the_control_a_colour_video_is_acted_on(tmp_path: Path) -> None:
    """Same link, same detector, a measurable video: frames go out actionable (so the test above means something)."""
    video = _write(tmp_path / "v.avi", [_field_frame(i) for i in range(N_FRAMES)])
    received, handoff, n = _run_over_udp(video, Hallucinating())
    assert len(received) == N_FRAMES
    assert any(not m.holds for m in received)


def test_decoder_sees_the_same_frames_from_raw_bytes() -> None:
    host, ctrl = memory_pair()
    h = HandOff(host)
    h(result(confidence=math.nan))
    raw = b"".join(ctrl._inbox)
    dec = StreamDecoder()
    assert dec.feed("not bytes") == [] and dec.feed(None) == []
    (msg,) = dec.feed(memoryview(raw))
    assert msg.holds and dec.stats.bad_input == 2
