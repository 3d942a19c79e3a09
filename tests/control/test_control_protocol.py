"""Wire protocol: CRC, round trips, a decoder that survives any byte stream, and the published test vectors."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cropline.control.protocol import (
    SYNC,
    FaultCode,
    OffsetFlags,
    OffsetMessage,
    StatusMessage,
    StreamDecoder,
    ValveState,
    crc16_ccitt_false,
    decode_frame,
    encode,
)

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"

finite = dict(allow_nan=False, allow_infinity=False)
offset_messages = st.builds(
    OffsetMessage,
    offset_mm=st.one_of(st.floats(-2_000_000, 2_000_000, **finite), st.just(math.nan)),
    heading_deg=st.one_of(st.floats(-327.0, 327.0, **finite), st.just(math.nan)),
    confidence=st.floats(0.0, 1.0, **finite),
    speed_mps=st.one_of(st.floats(0.0, 65.0, **finite), st.just(math.nan)),
    seq=st.integers(0, 2**32 - 1),
    timestamp_s=st.floats(0.0, 4e9, **finite),
    flags=st.integers(0, 0xFFFF).map(OffsetFlags),
    apply_delay_s=st.floats(0.0, 65.0, **finite),
)
status_messages = st.builds(
    StatusMessage,
    seq=st.integers(0, 2**32 - 1),
    ack_seq=st.integers(0, 2**32 - 1),
    timestamp_s=st.floats(0.0, 4e9, **finite),
    position_mm=st.one_of(st.floats(-2_000_000, 2_000_000, **finite), st.just(math.nan)),
    setpoint_mm=st.one_of(st.floats(-2_000_000, 2_000_000, **finite), st.just(math.nan)),
    valve_command=st.floats(-1.0, 1.0, **finite),
    valve_state=st.sampled_from(list(ValveState)),
    faults=st.integers(0, 0xFFFF).map(FaultCode),
)

# quantisation steps on the wire, per field (half a step is the largest rounding error)
STEPS = {"offset_mm": 1e-3, "heading_deg": 1e-2, "confidence": 1e-4, "speed_mps": 1e-3, "timestamp_s": 1e-6,
         "apply_delay_s": 1e-3, "position_mm": 1e-3, "setpoint_mm": 1e-3, "valve_command": 1e-4}


def assert_same(sent, got) -> None:
    for f in dataclasses.fields(sent):
        a, b = getattr(sent, f.name), getattr(got, f.name)
        if f.name in STEPS:
            if math.isnan(a):
                assert math.isnan(b), f.name
            else:
                # float64 carries timestamps near 4e9 s to about 5e-7 s; allow that on top of half a step
                assert abs(a - b) <= STEPS[f.name] / 2 + 1e-9 * max(abs(a), 1.0), (f.name, a, b)
        elif f.name == "flags":
            assert int(b) & int(a) == int(a)  # the encoder may add the NaN flags, never drop one
        else:
            assert a == b, f.name


def test_crc_check_value() -> None:
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert crc16_ccitt_false(b"") == 0xFFFF


@settings(max_examples=300, deadline=None)
@given(offset_messages)
def test_offset_round_trip(msg: OffsetMessage) -> None:
    got = decode_frame(encode(msg))
    assert isinstance(got, OffsetMessage)
    assert_same(msg, got)
    if math.isnan(msg.offset_mm):
        assert got.flags & OffsetFlags.OFFSET_INVALID and got.holds


@settings(max_examples=300, deadline=None)
@given(status_messages)
def test_status_round_trip(msg: StatusMessage) -> None:
    got = decode_frame(encode(msg))
    assert isinstance(got, StatusMessage)
    assert_same(msg, got)


def test_unsendable_values_raise() -> None:
    with pytest.raises(ValueError, match="offset_mm"):
        encode(OffsetMessage(offset_mm=math.inf))
    with pytest.raises(ValueError, match="speed_mps"):
        encode(OffsetMessage(offset_mm=0.0, speed_mps=-1.0))
    with pytest.raises(ValueError, match="seq"):
        OffsetMessage(offset_mm=0.0, seq=2**32)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_decoder_never_crashes_on_garbage(data: bytes) -> None:
    d = StreamDecoder()
    for m in d.feed(data):
        # anything it does return went through the CRC, so it must re-encode to a valid frame
        assert decode_frame(encode(m)) is not None
    assert len(d._buf) <= 5 + 64 + 2


def _no_sync(data: bytes) -> bytes:
    return data.replace(SYNC[:1], b"")


@settings(max_examples=200, deadline=None)
@given(offset_messages, st.integers(0, 0xFFFF), st.binary(max_size=40), st.binary(max_size=40))
def test_every_frame_with_a_bad_crc_is_rejected(msg, bad_crc, before, after) -> None:
    frame = bytearray(encode(msg))
    good = int.from_bytes(frame[-2:], "little")
    if bad_crc == good:
        bad_crc ^= 0x0001
    frame[-2:] = bad_crc.to_bytes(2, "little")
    d = StreamDecoder()
    assert d.feed(_no_sync(before) + bytes(frame) + _no_sync(after)) == []
    assert d.stats.crc_errors == 1


@settings(max_examples=200, deadline=None)
@given(offset_messages, st.data())
def test_any_single_byte_corruption_is_rejected(msg, data) -> None:
    frame = bytearray(encode(msg))
    i = data.draw(st.integers(2, len(frame) - 1))  # any byte after the sync
    delta = data.draw(st.integers(1, 255))
    frame[i] ^= delta
    assert StreamDecoder().feed(bytes(frame)) == []


@settings(max_examples=100, deadline=None)
@given(st.lists(offset_messages, min_size=1, max_size=5), st.lists(st.binary(max_size=30), min_size=6, max_size=6),
       st.integers(1, 7))
def test_resync_finds_every_frame_between_garbage_in_any_chunking(msgs, garbage, chunk) -> None:
    # garbage without a sync pattern in it, so that it cannot swallow the next real frame's header
    garbage = [_no_sync(g) for g in garbage]
    stream = garbage[0] + b"".join(encode(m) + g for m, g in zip(msgs, garbage[1:], strict=False))
    d = StreamDecoder()
    got = []
    for k in range(0, len(stream), chunk):
        got += d.feed(stream[k:k + chunk])
    assert [m.seq for m in got] == [m.seq for m in msgs]


def _doc_vectors() -> list[dict[str, str]]:
    text = DOC.read_text(encoding="utf-8")
    blocks = re.findall(r"```text\n(.*?)```", text, flags=re.S)
    out = []
    for block in blocks:
        entry = dict(line.split(": ", 1) for line in block.strip().splitlines())
        out.append(entry)
    return out


def _message_from_fields(kind: str, fields: str):
    cls = {"OffsetMessage": OffsetMessage, "StatusMessage": StatusMessage}[kind]
    kwargs = {}
    for item in fields.split():
        key, value = item.split("=")
        kwargs[key] = int(value) if key in ("seq", "ack_seq", "flags", "faults", "valve_state") else float(value)
    return cls(**kwargs)


def test_doc_has_the_vectors() -> None:
    names = [v["vector"] for v in _doc_vectors()]
    assert {"crc-check", "offset-basic", "offset-row-lost", "offset-fused-wrap", "status-extend",
            "status-faults"} <= set(names)


@pytest.mark.parametrize("vector", [v for v in _doc_vectors() if "hex" in v], ids=lambda v: v["vector"])
def test_doc_vectors_match_the_code(vector) -> None:
    msg = _message_from_fields(vector["type"], vector["fields"])
    frame = bytes.fromhex(vector["hex"])
    assert encode(msg) == frame
    got = decode_frame(frame)
    assert type(got) is type(msg)
    assert_same(msg, got)
    assert int(getattr(got, "flags", 0)) == int(getattr(msg, "flags", 0))


def test_doc_crc_vector_and_resync_stream() -> None:
    vectors = {v["vector"]: v for v in _doc_vectors()}
    crc = vectors["crc-check"]
    assert crc16_ccitt_false(crc["ascii"].encode()) == int(crc["crc"], 16)
    damaged = bytearray.fromhex(vectors["offset-basic"]["hex"])
    damaged[-1] = 0x60
    intact = bytes.fromhex(vectors["offset-row-lost"]["hex"])
    d = StreamDecoder()
    got = d.feed(bytes.fromhex("00 a5 5a 01 01 1a") + bytes(damaged) + intact)
    assert [m.seq for m in got] == [8]
    assert d.stats.crc_errors == 2  # as docs/protocol.md says


def test_unknown_type_with_good_crc_is_skipped_whole_and_bad_version_dropped() -> None:
    body = bytes((1, 0x42, 3)) + b"abc"
    unknown = SYNC + body + crc16_ccitt_false(body).to_bytes(2, "little")
    v2 = bytearray(encode(OffsetMessage(offset_mm=1.0, seq=1)))
    v2[2] = 2
    good = encode(OffsetMessage(offset_mm=2.0, seq=2))
    d = StreamDecoder()
    got = d.feed(unknown + bytes(v2) + good)
    assert [m.seq for m in got] == [2]
    assert d.stats.unknown_type == 1 and d.stats.bad_version == 1


def test_reserved_codes_are_malformed_not_crashes() -> None:
    frame = bytearray(encode(OffsetMessage(offset_mm=1.0)))
    frame[5 + 12:5 + 14] = (10_001).to_bytes(2, "little")  # confidence code > 10000
    body = bytes(frame[2:-2])
    frame[-2:] = crc16_ccitt_false(body).to_bytes(2, "little")
    d = StreamDecoder()
    assert d.feed(bytes(frame)) == []
    assert d.stats.malformed == 1


any_value = st.one_of(st.floats(), st.integers(-(2**70), 2**70), st.none(), st.text(max_size=3), st.booleans())


@settings(max_examples=400, deadline=None)
@given(offset=any_value, heading=any_value, confidence=any_value, speed=any_value, seq=any_value, t=any_value,
       delay=any_value)
def test_safe_offset_message_always_encodes(offset, heading, confidence, speed, seq, t, delay) -> None:
    from cropline.control.protocol import safe_offset_message

    msg, reasons = safe_offset_message(offset_mm=offset, heading_deg=heading, confidence=confidence,
                                       speed_mps=speed, seq=seq, timestamp_s=t, apply_delay_s=delay)
    got = decode_frame(encode(msg))  # never raises
    if reasons:
        assert got.holds and got.flags & OffsetFlags.INVALID_VALUE and got.flags & OffsetFlags.LOW_CONFIDENCE


def test_safe_offset_message_keeps_good_values_and_legal_nans() -> None:
    from cropline.control.protocol import safe_offset_message

    msg, reasons = safe_offset_message(offset_mm=-23.5, heading_deg=math.nan, confidence=0.9, speed_mps=math.nan,
                                       seq=7, timestamp_s=12.5, apply_delay_s=0.25)
    assert reasons == [] and not msg.holds and msg.offset_mm == -23.5 and msg.apply_delay_s == 0.25
    msg, reasons = safe_offset_message(offset_mm=2_000_001.0, confidence=0.9)
    assert math.isnan(msg.offset_mm) and msg.holds and "offset_mm" in reasons[0]


def test_invalid_value_flag_means_hold_and_is_documented() -> None:
    from cropline.control.protocol import DO_NOT_ACT

    assert OffsetMessage(offset_mm=1.0, flags=OffsetFlags.INVALID_VALUE).holds
    assert DO_NOT_ACT & OffsetFlags.LOW_CONFIDENCE and DO_NOT_ACT & OffsetFlags.INVALID_VALUE
    assert not OffsetMessage(offset_mm=1.0, flags=OffsetFlags.HEADING_INVALID | OffsetFlags.SPEED_UNKNOWN).holds
    assert "`0x0100` INVALID_VALUE" in DOC.read_text()


@pytest.mark.parametrize("junk", ["a5 5a", None, 17, 1.5, [0xA5, 0x5A], object()])
def test_feed_ignores_and_counts_what_is_not_bytes(junk) -> None:
    frame = encode(OffsetMessage(offset_mm=3.0, seq=9))
    d = StreamDecoder()
    assert d.feed(frame[:10]) == []
    assert d.feed(junk) == []  # the receiving loop goes on
    assert [m.seq for m in d.feed(bytearray(frame[10:]))] == [9]
    assert d.stats.bad_input == 1 and d.stats.errors == 1
    assert [m.seq for m in d.feed(memoryview(frame))] == [9]


def test_decode_frame_rejects_non_bytes_with_a_value_error() -> None:
    with pytest.raises(ValueError, match="bytes"):
        decode_frame("a55a")
    with pytest.raises(ValueError, match="bytes"):
        decode_frame(None)
