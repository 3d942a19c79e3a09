"""The wire format between the vision computer (host) and the valve controller (an STM32 in both papers).

Why binary and framed: a UART at 115 200 baud carries a 33-byte offset frame in under 3 ms, the controller parses it
without a float parser, and a receiver that joins mid-stream (or sees line noise) finds the next frame by its sync
bytes and rejects anything whose CRC does not match. The full description with test vectors is ``docs/protocol.md``.

Frame (all multi-byte fields little-endian)::

    offset  size  field
    0       1     sync 0xA5
    1       1     sync 0x5A
    2       1     version (PROTOCOL_VERSION = 1)
    3       1     message type (0x01 offset, host → controller; 0x81 status, controller → host)
    4       1     payload length N (26 for offset, 29 for status)
    5       N     payload
    5 + N   2     CRC-16/CCITT-FALSE of bytes 2 .. 4 + N (version, type, length, payload), little-endian

CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR; the CRC of the ASCII
bytes ``"123456789"`` is 0x29B1.

Typical use on the host, once per video frame::

    from cropline.control.protocol import OffsetMessage, OffsetFlags
    msg = OffsetMessage(offset_mm=-12.5, heading_deg=0.8, confidence=0.93, speed_mps=0.62, seq=41,
                        timestamp_s=capture_time_s, flags=OffsetFlags(0))
    frame = encode(msg)               # bytes, ready for any transport
    decoder = StreamDecoder()
    messages = decoder.feed(frame)    # [OffsetMessage(...)], quantised as the wire stores it

Quantisation on the wire: offset 1 µm, heading 0.01°, confidence 1e-4, speed 1 mm/s, timestamp 1 µs, apply delay
1 ms. A value that does not exist (NaN) has a reserved code and decodes back to NaN.

``encode`` raises ValueError for a value the wire cannot carry. A sender that must never raise (the per-frame
hand-off) builds its message with :func:`safe_offset_message` instead: every unsendable value is replaced (NaN or
clamped) and the frame is flagged ``INVALID_VALUE | LOW_CONFIDENCE`` — "do not act" for any controller, including
one that predates the ``INVALID_VALUE`` bit.
"""

from __future__ import annotations

import math
import numbers
import struct
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import ClassVar

SYNC = b"\xa5\x5a"
PROTOCOL_VERSION = 1
HEADER_SIZE = 5  # sync (2) + version + type + length
CRC_SIZE = 2
#: Longest payload any version-1 message may declare; a longer length byte is garbage, not a frame.
MAX_PAYLOAD = 64

_I32_NAN = -(2**31)  # reserved code: "no value" for signed 32-bit fields
_I16_NAN = -(2**15)  # reserved code for signed 16-bit fields
_U16_NAN = 0xFFFF  # reserved code for unsigned 16-bit fields


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0); ``b"123456789"`` → 0x29B1."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


class MessageType(IntEnum):
    OFFSET = 0x01
    STATUS = 0x81


class OffsetFlags(IntFlag):
    """Host → controller flags. Any of ``ROW_LOST``, ``LOW_CONFIDENCE``, ``OFFSET_INVALID``, ``NEUTRAL`` or
    ``INVALID_VALUE`` tells the controller to hold (:data:`DO_NOT_ACT`)."""

    ROW_LOST = 0x0001  # the perception found no row in this frame
    LOW_CONFIDENCE = 0x0002  # a row was found, but the host does not trust it
    OFFSET_INVALID = 0x0004  # offset_mm is NaN (set automatically by the encoder)
    SPEED_UNKNOWN = 0x0008  # speed_mps is NaN (set automatically)
    HEADING_INVALID = 0x0010  # heading_deg is NaN (set automatically)
    NEUTRAL = 0x0020  # operator or host asks for neutral (e.g. headland turn)
    SOURCE_GNSS = 0x0040  # the offset came from GNSS cross-track error, not vision
    SOURCE_FUSED = 0x0080  # the offset is a vision + GNSS blend
    # the host replaced a value it could not send (NaN/inf/out of range); always sent with LOW_CONFIDENCE too,
    # so a controller that predates this bit holds as well
    INVALID_VALUE = 0x0100


#: Flags on which a controller must not act on the frame's offset.
DO_NOT_ACT = (OffsetFlags.ROW_LOST | OffsetFlags.LOW_CONFIDENCE | OffsetFlags.OFFSET_INVALID | OffsetFlags.NEUTRAL
              | OffsetFlags.INVALID_VALUE)


class FaultCode(IntFlag):
    """Controller → host fault bits (also what :class:`cropline.control.watchdog.Watchdog` reports)."""

    OFFSET_TIMEOUT = 0x0001  # no offset frame for longer than the watchdog timeout
    OFFSET_INVALID = 0x0002  # NaN / implausible offset
    LOW_CONFIDENCE = 0x0004  # confidence below the threshold, or the host flagged it
    ROW_LOST = 0x0008
    STROKE_END_LOW = 0x0010  # cylinder at the retracted end: retract commands are refused
    STROKE_END_HIGH = 0x0020  # cylinder at the extended end: extend commands are refused
    SETPOINT_CLAMPED = 0x0040  # the offset asked for a position beyond the stroke
    SENSOR_FAULT = 0x0080  # position sensor NaN or out of range
    NEUTRAL_REQUESTED = 0x0100
    LINK_ERRORS = 0x0200  # CRC or framing errors seen since the last status


class ValveState(IntEnum):
    """Relay valve spool: retract (implement left), neutral (hold), extend (implement right)."""

    RETRACT = -1
    NEUTRAL = 0
    EXTEND = 1


def _q(value: float, scale: float, lo: int, hi: int, nan_code: int | None, name: str) -> int:
    """Quantise ``value`` to an integer code ``round(value * scale)``; NaN → ``nan_code``; out of range → error."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        if nan_code is None:
            raise ValueError(f"{name}: NaN is not allowed")
        return nan_code
    if math.isinf(value):
        raise ValueError(f"{name}: {value} cannot be sent; the wire range is [{lo / scale}, {hi / scale}]")
    code = round(value * scale)
    if not lo <= code <= hi:
        raise ValueError(f"{name}: {value} is outside the wire range [{lo / scale}, {hi / scale}]")
    return code


def _dq(code: int, scale: float, nan_code: int | None) -> float:
    return math.nan if nan_code is not None and code == nan_code else code / scale


@dataclass(frozen=True)
class OffsetMessage:
    """One frame's result, host → controller (message type 0x01, 26-byte payload).

    Attributes:
        offset_mm: lateral offset of the implement from the target row, mm; positive = implement RIGHT of the row
            (shift left). NaN when there is none (the encoder then sets ``OFFSET_INVALID``).
        heading_deg: the tractor's heading relative to the row, degrees, positive = pointing right of the row
            (so the offset grows as it drives on); NaN = unknown (the encoder sets ``HEADING_INVALID``).
        confidence: 0..1, the perception's confidence in this offset.
        speed_mps: forward speed over ground, m/s (NaN = unknown).
        seq: frame counter, 0 .. 2**32 − 1 (the sender wraps it).
        timestamp_s: image capture time on the host's clock, seconds ≥ 0 (1 µs on the wire).
        flags: :class:`OffsetFlags`.
        apply_delay_s: how long after receiving this frame the controller should apply it (Eq. 12's T_w when the
            controller does the scheduling; 0 = now, which is what a host that schedules itself sends). 0..65.534 s.
    """

    offset_mm: float
    heading_deg: float = 0.0
    confidence: float = 1.0
    speed_mps: float = math.nan
    seq: int = 0
    timestamp_s: float = 0.0
    flags: OffsetFlags = OffsetFlags(0)
    apply_delay_s: float = 0.0

    TYPE: ClassVar[MessageType] = MessageType.OFFSET
    _FORMAT: ClassVar[struct.Struct] = struct.Struct("<IQHihHHH")

    def __post_init__(self) -> None:
        object.__setattr__(self, "flags", OffsetFlags(int(self.flags)))
        if not 0 <= int(self.seq) < 2**32:
            raise ValueError(f"OffsetMessage.seq: {self.seq} is outside 0 .. 2**32 - 1")
        if not (0.0 <= self.confidence <= 1.0) and not math.isnan(self.confidence):
            raise ValueError(f"OffsetMessage.confidence: {self.confidence} is outside [0, 1]")

    @property
    def holds(self) -> bool:
        """True when the host itself says: do not act on this offset."""
        return bool(self.flags & DO_NOT_ACT)

    def pack_payload(self) -> bytes:
        flags = self.flags
        if math.isnan(self.offset_mm):
            flags |= OffsetFlags.OFFSET_INVALID
        if math.isnan(self.speed_mps):
            flags |= OffsetFlags.SPEED_UNKNOWN
        if math.isnan(self.heading_deg):
            flags |= OffsetFlags.HEADING_INVALID
        return self._FORMAT.pack(
            int(self.seq),
            _q(self.timestamp_s, 1e6, 0, 2**64 - 1, None, "timestamp_s"),
            _q(self.confidence, 1e4, 0, 10_000, None, "confidence"),
            _q(self.offset_mm, 1e3, -(2**31) + 1, 2**31 - 1, _I32_NAN, "offset_mm"),
            _q(self.heading_deg, 1e2, -(2**15) + 1, 2**15 - 1, _I16_NAN, "heading_deg"),
            _q(self.speed_mps, 1e3, 0, 0xFFFE, _U16_NAN, "speed_mps"),
            int(flags),
            _q(self.apply_delay_s, 1e3, 0, 0xFFFE, None, "apply_delay_s"),
        )

    @classmethod
    def unpack_payload(cls, payload: bytes) -> OffsetMessage:
        seq, ts, conf, off, head, speed, flags, delay = cls._FORMAT.unpack(payload)
        if conf > 10_000:
            raise ValueError(f"confidence code {conf} > 10000")
        if delay == _U16_NAN:
            raise ValueError("apply_delay code 0xFFFF is reserved")
        return cls(offset_mm=_dq(off, 1e3, _I32_NAN), heading_deg=_dq(head, 1e2, _I16_NAN), confidence=conf / 1e4,
                   speed_mps=_dq(speed, 1e3, _U16_NAN), seq=seq, timestamp_s=ts / 1e6, flags=OffsetFlags(flags),
                   apply_delay_s=delay / 1e3)


#: Largest |offset| a host sends, mm (the wire carries ±2147.483 m; no implement is 2 km off its row).
MAX_OFFSET_MM = 2_000_000.0
#: Largest |heading| a host sends, degrees: a tractor pointing across the row is not following it.
MAX_HEADING_DEG = 90.0
MAX_SPEED_MPS = 0xFFFE / 1e3  # 65.534 m/s, the wire's limit
MAX_APPLY_DELAY_S = 0xFFFE / 1e3  # 65.534 s
MAX_TIMESTAMP_S = 1e13  # s (317 000 years); the wire's u64 µs reaches 1.8e13 s


def _real(value: object) -> float | None:
    """``float(value)`` for a real number (``bool`` excluded), else ``None``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        return None


def safe_offset_message(offset_mm: float, heading_deg: float = math.nan, confidence: float = 0.0,
                        speed_mps: float = math.nan, seq: int = 0, timestamp_s: float = 0.0,
                        flags: OffsetFlags | int = OffsetFlags(0),
                        apply_delay_s: float = 0.0) -> tuple[OffsetMessage, list[str]]:
    """An :class:`OffsetMessage` that :func:`encode` always accepts, and the reasons for each value it replaced.

    NaN stays a legal "none" for ``offset_mm`` (→ ``OFFSET_INVALID``, do not act), ``heading_deg`` (→
    ``HEADING_INVALID``; the controller may still act on the offset, as in image-space mode) and ``speed_mps``
    (→ ``SPEED_UNKNOWN``). These are *unsendable* and replaced, with the frame flagged
    ``INVALID_VALUE | LOW_CONFIDENCE``:

    ============== =========================================== ==========================
    field          unsendable                                  sent instead
    ============== =========================================== ==========================
    offset_mm      ±inf, beyond ± :data:`MAX_OFFSET_MM`         NaN (``OFFSET_INVALID``)
    heading_deg    ±inf, beyond ± :data:`MAX_HEADING_DEG`       NaN
    confidence     NaN, ±inf, outside [0, 1]                   clamped to [0, 1], NaN → 0
    speed_mps      ±inf, < 0, > :data:`MAX_SPEED_MPS`            NaN
    seq            not an integer                              its value mod 2³² (else 0)
    any            not a real number (a str, None, a bool)     NaN, then as above
    timestamp_s    NaN, ±inf, < 0, > :data:`MAX_TIMESTAMP_S`      clamped, NaN → 0
    apply_delay_s  NaN, ±inf, < 0, > :data:`MAX_APPLY_DELAY_S`   clamped, NaN → 0
    ============== =========================================== ==========================
    """
    reasons: list[str] = []
    try:
        out_flags = OffsetFlags(int(flags) & 0xFFFF)
    except (TypeError, ValueError, OverflowError):
        out_flags = OffsetFlags(0)
        reasons.append(f"flags {flags!r} is not an integer")

    def bad(name: str, value: object, why: str) -> None:
        reasons.append(f"{name}={value!r} {why}")

    def real(name: str, value: object) -> float:
        v = _real(value)
        if v is None:
            bad(name, value, "is not a number")
            return math.nan
        return v

    off = real("offset_mm", offset_mm)
    if math.isinf(off) or (math.isfinite(off) and abs(off) > MAX_OFFSET_MM):
        bad("offset_mm", offset_mm, f"is beyond ±{MAX_OFFSET_MM:g} mm")
        off = math.nan
    head = real("heading_deg", heading_deg)
    if math.isinf(head) or (math.isfinite(head) and abs(head) > MAX_HEADING_DEG):
        bad("heading_deg", heading_deg, f"is beyond ±{MAX_HEADING_DEG:g} deg")
        head = math.nan
    conf = real("confidence", confidence)
    if not 0.0 <= conf <= 1.0:
        bad("confidence", confidence, "is not in [0, 1]")
        conf = 0.0 if math.isnan(conf) else min(max(conf, 0.0), 1.0)
    speed = real("speed_mps", speed_mps)
    if math.isinf(speed) or (math.isfinite(speed) and not 0.0 <= speed <= MAX_SPEED_MPS):
        bad("speed_mps", speed_mps, f"is not in [0, {MAX_SPEED_MPS:g}] m/s")
        speed = math.nan
    try:
        seq_out = int(seq) % 2**32
        if seq_out != seq:
            bad("seq", seq, "is outside 0 .. 2**32 - 1 (wrapped)")
    except (TypeError, ValueError, OverflowError):
        bad("seq", seq, "is not an integer")
        seq_out = 0
    ts = real("timestamp_s", timestamp_s)
    if not 0.0 <= ts <= MAX_TIMESTAMP_S:
        bad("timestamp_s", timestamp_s, "is not a time >= 0")
        ts = 0.0 if math.isnan(ts) else min(max(ts, 0.0), MAX_TIMESTAMP_S)
    delay = real("apply_delay_s", apply_delay_s)
    if not 0.0 <= delay <= MAX_APPLY_DELAY_S:
        bad("apply_delay_s", apply_delay_s, f"is not in [0, {MAX_APPLY_DELAY_S:g}] s")
        delay = 0.0 if math.isnan(delay) else min(max(delay, 0.0), MAX_APPLY_DELAY_S)
    if reasons:
        out_flags |= OffsetFlags.INVALID_VALUE | OffsetFlags.LOW_CONFIDENCE
    msg = OffsetMessage(offset_mm=off, heading_deg=head, confidence=conf, speed_mps=speed, seq=seq_out,
                        timestamp_s=ts, flags=out_flags, apply_delay_s=delay)
    return msg, reasons


@dataclass(frozen=True)
class StatusMessage:
    """Controller → host report (message type 0x81, 29-byte payload), sent at the controller's status rate.

    Attributes:
        seq: status counter, 0 .. 2**32 − 1.
        ack_seq: ``seq`` of the last offset frame the controller accepted.
        timestamp_s: controller clock, seconds (1 µs on the wire).
        position_mm: measured actuator position: cylinder extension 0..stroke mm for the relay/cylinder rig, the
            hitch's lateral swing in mm for the four-bar rig. NaN = sensor fault.
        setpoint_mm: the position the controller is driving to, same frame as ``position_mm`` (NaN = none).
        valve_command: −1..1, the command at the valve (relay: exactly −1, 0 or 1; proportional: spool fraction).
        valve_state: :class:`ValveState` of the relay spool (sign of the command for a proportional valve).
        faults: :class:`FaultCode` bits active now.
    """

    seq: int = 0
    ack_seq: int = 0
    timestamp_s: float = 0.0
    position_mm: float = math.nan
    setpoint_mm: float = math.nan
    valve_command: float = 0.0
    valve_state: ValveState = ValveState.NEUTRAL
    faults: FaultCode = field(default=FaultCode(0))

    TYPE: ClassVar[MessageType] = MessageType.STATUS
    _FORMAT: ClassVar[struct.Struct] = struct.Struct("<IIQiihbH")

    def __post_init__(self) -> None:
        object.__setattr__(self, "faults", FaultCode(int(self.faults)))
        object.__setattr__(self, "valve_state", ValveState(int(self.valve_state)))
        for name in ("seq", "ack_seq"):
            if not 0 <= int(getattr(self, name)) < 2**32:
                raise ValueError(f"StatusMessage.{name}: {getattr(self, name)} is outside 0 .. 2**32 - 1")

    def pack_payload(self) -> bytes:
        return self._FORMAT.pack(
            int(self.seq), int(self.ack_seq),
            _q(self.timestamp_s, 1e6, 0, 2**64 - 1, None, "timestamp_s"),
            _q(self.position_mm, 1e3, -(2**31) + 1, 2**31 - 1, _I32_NAN, "position_mm"),
            _q(self.setpoint_mm, 1e3, -(2**31) + 1, 2**31 - 1, _I32_NAN, "setpoint_mm"),
            _q(self.valve_command, 1e4, -10_000, 10_000, None, "valve_command"),
            int(self.valve_state),
            int(self.faults),
        )

    @classmethod
    def unpack_payload(cls, payload: bytes) -> StatusMessage:
        seq, ack, ts, pos, sp, cmd, state, faults = cls._FORMAT.unpack(payload)
        if not -10_000 <= cmd <= 10_000:
            raise ValueError(f"valve_command code {cmd} outside ±10000")
        if state not in (-1, 0, 1):
            raise ValueError(f"valve_state {state} is not -1, 0 or 1")
        return cls(seq=seq, ack_seq=ack, timestamp_s=ts / 1e6, position_mm=_dq(pos, 1e3, _I32_NAN),
                   setpoint_mm=_dq(sp, 1e3, _I32_NAN), valve_command=cmd / 1e4, valve_state=ValveState(state),
                   faults=FaultCode(faults))


Message = OffsetMessage | StatusMessage
MESSAGE_CLASSES: dict[int, type[OffsetMessage] | type[StatusMessage]] = {
    int(MessageType.OFFSET): OffsetMessage,
    int(MessageType.STATUS): StatusMessage,
}
PAYLOAD_SIZES: dict[int, int] = {t: c._FORMAT.size for t, c in MESSAGE_CLASSES.items()}


def encode(message: Message) -> bytes:
    """One complete frame (sync, header, payload, CRC) for ``message``; raises ValueError for unsendable values."""
    payload = message.pack_payload()
    body = bytes((PROTOCOL_VERSION, int(message.TYPE), len(payload))) + payload
    return SYNC + body + crc16_ccitt_false(body).to_bytes(2, "little")


@dataclass
class DecoderStats:
    """What the decoder has seen; a rising ``crc_errors`` on a serial link usually means a wrong baud rate."""

    frames: int = 0
    crc_errors: int = 0
    bad_version: int = 0
    bad_length: int = 0
    unknown_type: int = 0
    malformed: int = 0  # CRC fine but a field holds a reserved or impossible code
    discarded_bytes: int = 0
    bad_input: int = 0  # feed() calls with something that is not bytes-like (str, None, a number): ignored

    @property
    def errors(self) -> int:
        return (self.crc_errors + self.bad_version + self.bad_length + self.unknown_type + self.malformed
                + self.bad_input)


class StreamDecoder:
    """Turns an arbitrary byte stream into messages, resynchronising after garbage.

    Feed it whatever the link delivers (partial frames, several frames, noise); it returns each complete, valid
    frame once. A candidate frame is accepted only if its version is 1, its length matches its type and its CRC
    matches; otherwise the decoder skips one byte past the false sync and searches again, so a valid frame that
    starts inside garbage is still found. The buffer never holds more than one maximal frame of pending bytes.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = DecoderStats()

    def reset(self) -> None:
        """Forget buffered bytes (after a reconnect) but keep the counters."""
        self.stats.discarded_bytes += len(self._buf)
        self._buf.clear()

    def _skip(self, n: int) -> None:
        del self._buf[:n]
        self.stats.discarded_bytes += n

    def feed(self, data: bytes | bytearray | memoryview) -> list[Message]:
        """Append ``data`` and return every message completed by it, in stream order.

        ``data`` is anything bytes-like (``bytes``, ``bytearray``, ``memoryview``, any buffer: its raw bytes). Any
        other value — a ``str`` (bytes that someone decoded), ``None`` (a read that returned nothing), a number — is
        not part of the stream: it is ignored, counted in ``stats.bad_input`` (and so in ``stats.errors``), and
        ``[]`` is returned. A receiving loop therefore never dies on what its link layer hands it.
        """
        if isinstance(data, str) or data is None:
            self.stats.bad_input += 1
            return []
        try:
            with memoryview(data) as view:
                chunk = view.tobytes()
        except TypeError:
            self.stats.bad_input += 1
            return []
        self._buf += chunk
        out: list[Message] = []
        buf = self._buf
        while True:
            start = buf.find(SYNC)
            if start < 0:
                # keep a trailing first sync byte: the second may come with the next read
                keep = 1 if buf[-1:] == SYNC[:1] else 0
                self._skip(len(buf) - keep)
                return out
            if start:
                self._skip(start)
            if len(buf) < HEADER_SIZE:
                return out
            version, mtype, length = buf[2], buf[3], buf[4]
            if version != PROTOCOL_VERSION:
                self.stats.bad_version += 1
                self._skip(1)
                continue
            expected = PAYLOAD_SIZES.get(mtype)
            if length > MAX_PAYLOAD or (expected is not None and length != expected):
                self.stats.bad_length += 1
                self._skip(1)
                continue
            total = HEADER_SIZE + length + CRC_SIZE
            if len(buf) < total:
                return out
            body = bytes(buf[2:HEADER_SIZE + length])
            crc = int.from_bytes(buf[HEADER_SIZE + length:total], "little")
            if crc16_ccitt_false(body) != crc:
                self.stats.crc_errors += 1
                self._skip(1)
                continue
            if expected is None:  # a valid frame of a type this version does not know: skip it whole
                self.stats.unknown_type += 1
                self._skip(total)
                continue
            try:
                message = MESSAGE_CLASSES[mtype].unpack_payload(body[3:])
            except ValueError:
                self.stats.malformed += 1
                self._skip(total)
                continue
            del buf[:total]
            self.stats.frames += 1
            out.append(message)


def decode_frame(frame: bytes) -> Message:
    """Decode exactly one frame (for test vectors and tools); raises ValueError naming what is wrong."""
    if isinstance(frame, str) or frame is None:
        raise ValueError(f"decode_frame needs bytes, got {type(frame).__name__}")
    decoder = StreamDecoder()
    messages = decoder.feed(frame)
    if decoder.stats.bad_input:
        raise ValueError(f"decode_frame needs bytes, got {type(frame).__name__}")
    if len(messages) != 1 or decoder.stats.discarded_bytes:
        s = decoder.stats
        raise ValueError(f"not one valid frame: {len(messages)} decoded, crc_errors={s.crc_errors}, "
                         f"bad_version={s.bad_version}, bad_length={s.bad_length}, unknown_type={s.unknown_type}, "
                         f"malformed={s.malformed}, discarded {s.discarded_bytes} bytes")
    return messages[0]
