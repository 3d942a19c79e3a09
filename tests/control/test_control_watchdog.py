"""Watchdog and the controller loop: neutral within one control period, and a log line that says why."""

from __future__ import annotations

import logging
import math

import pytest

from cropline.control.controller import ControllerConfig, CylinderController
from cropline.control.protocol import FaultCode, OffsetFlags, OffsetMessage, StreamDecoder, encode
from cropline.control.watchdog import Watchdog, WatchdogConfig

PERIOD = 0.01


def _controller() -> CylinderController:
    return CylinderController(ControllerConfig(period_s=PERIOD))


def _run(ctrl: CylinderController, t0: float, t1: float, position: float, frames=None):
    """Tick from t0 to t1; ``frames(t)`` returns the messages arriving in that period."""
    out = []
    n = int(round((t1 - t0) / PERIOD))
    for k in range(n):
        t = t0 + k * PERIOD
        if frames is not None:
            ctrl.receive(frames(t), t)
        out.append((t, ctrl.tick(t, position)))
    return out


def _every_100ms(offset_mm=30.0, **kw):
    def frames(t):
        k = round(t / PERIOD)
        return [OffsetMessage(offset_mm=offset_mm, confidence=0.9, seq=k, timestamp_s=t, **kw)] if k % 10 == 0 else []
    return frames


def test_controller_drives_toward_the_row_with_the_project_sign() -> None:
    ctrl = _controller()
    res = _run(ctrl, 0.0, 0.3, 75.0, _every_100ms(offset_mm=30.0))
    t, last = res[-1]
    # +30 mm = implement right of the row → shift left → retract to 75 − 30 = 45 mm
    assert last.setpoint_mm == pytest.approx(45.0)
    assert last.valve_command == -1.0 and not last.verdict.neutral


def test_offsets_stop_neutral_within_one_period_of_the_timeout(caplog) -> None:
    ctrl = _controller()
    _run(ctrl, 0.0, 1.0, 75.0, _every_100ms())
    last_frame = 0.9
    with caplog.at_level(logging.WARNING, logger="cropline.control.watchdog"):
        res = _run(ctrl, 1.0, 1.6, 75.0, frames=None)
    deadline = last_frame + ctrl.config.watchdog.offset_timeout_s
    driving = [t for t, r in res if r.valve_command != 0]
    neutral = [t for t, r in res if r.valve_command == 0]
    assert max(driving) <= deadline + 1e-9 and min(neutral) <= deadline + PERIOD + 1e-9
    assert res[-1][1].verdict.faults & FaultCode.OFFSET_TIMEOUT
    assert "no offset for" in caplog.text


@pytest.mark.parametrize("bad, words, code", [
    (dict(offset_mm=math.nan), "invalid offset", FaultCode.OFFSET_INVALID),
    (dict(offset_mm=900.0), "invalid offset", FaultCode.OFFSET_INVALID),
    (dict(offset_mm=30.0, confidence=0.1), "low confidence", FaultCode.LOW_CONFIDENCE),
    (dict(offset_mm=30.0, flags=OffsetFlags.ROW_LOST), "row lost", FaultCode.ROW_LOST),
    (dict(offset_mm=30.0, flags=OffsetFlags.NEUTRAL), "host requested neutral", FaultCode.NEUTRAL_REQUESTED),
])
def test_bad_frame_neutral_in_the_same_period(bad, words, code, caplog) -> None:
    ctrl = _controller()
    _run(ctrl, 0.0, 0.5, 75.0, _every_100ms())
    assert ctrl.last.valve_command != 0
    msg = OffsetMessage(**{"confidence": 0.9, "seq": 99, **bad})
    # through the real wire format, as the firmware would get it
    decoded = StreamDecoder().feed(encode(msg))
    with caplog.at_level(logging.WARNING, logger="cropline.control.watchdog"):
        ctrl.receive(decoded, 0.5)
        r = ctrl.tick(0.5, 75.0)
    assert r.valve_command == 0.0 and r.verdict.faults & code
    assert words in caplog.text
    # and the controller comes back when good frames return
    res = _run(ctrl, 0.51, 0.8, 75.0, _every_100ms())
    assert res[-1][1].valve_command != 0
    assert "cleared" in ctrl.watchdog.events[-1].reason


def test_command_beyond_the_stroke_is_clamped_and_the_end_is_never_pushed(caplog) -> None:
    ctrl = _controller()
    with caplog.at_level(logging.WARNING, logger="cropline.control.watchdog"):
        res = _run(ctrl, 0.0, 0.3, 75.0, _every_100ms(offset_mm=250.0))  # asks for 75 − 250 = −175 mm
    assert res[-1][1].setpoint_mm == pytest.approx(2.0)  # the stroke minus the end margin
    assert res[-1][1].verdict.faults & FaultCode.SETPOINT_CLAMPED
    assert "beyond the stroke" in caplog.text
    # at the retracted end: retract refused in the same period, extend still allowed
    r = ctrl.tick(0.3, 1.5)
    assert r.valve_command == 0.0 and r.verdict.faults & FaultCode.STROKE_END_LOW
    ctrl.receive([OffsetMessage(offset_mm=-40.0, confidence=0.9, seq=500)], 0.31)
    assert ctrl.tick(0.31, 1.5).valve_command == 1.0


def test_sensor_fault_goes_neutral() -> None:
    ctrl = _controller()
    _run(ctrl, 0.0, 0.3, 75.0, _every_100ms())
    r = ctrl.tick(0.3, math.nan)
    assert r.valve_command == 0.0 and r.verdict.faults & FaultCode.SENSOR_FAULT


def test_apply_delay_is_honoured_by_the_controller() -> None:
    ctrl = _controller()
    ctrl.receive([OffsetMessage(offset_mm=20.0, confidence=0.9, seq=1, apply_delay_s=0.25)], 0.0)
    assert math.isnan(ctrl.tick(0.0, 75.0).setpoint_mm)
    assert math.isnan(ctrl.tick(0.24, 75.0).setpoint_mm)
    assert ctrl.tick(0.25, 75.0).setpoint_mm == pytest.approx(55.0)


def test_watchdog_alone_reports_no_offset_yet() -> None:
    wd = Watchdog(WatchdogConfig())
    v = wd.check(0.0, 75.0)
    assert v.neutral and v.faults == FaultCode.OFFSET_TIMEOUT
    assert wd.events[0].reason == "valve neutral: no offset received yet"


def test_status_frame_reports_the_state() -> None:
    ctrl = _controller()
    _run(ctrl, 0.0, 0.3, 75.0, _every_100ms(offset_mm=-10.0))
    st = ctrl.status(0.3, 75.0)
    assert st.setpoint_mm == pytest.approx(85.0) and st.valve_state == 1 and st.ack_seq == 20
