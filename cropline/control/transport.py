"""Links that carry protocol frames: serial (pyserial, reconnecting), UDP, and an in-memory loop for tests.

The offset pipeline calls, per video frame::

    from cropline.control.transport import open_transport
    from cropline.control.protocol import OffsetMessage
    tx = open_transport("udp:127.0.0.1:5005")      # or "serial:/dev/ttyUSB0@115200", or "memory:"
    tx.send(OffsetMessage(offset_mm=-12.5, confidence=0.9, seq=k, timestamp_s=t))
    tx.close()

Why ``send`` returns a bool and never raises for a link problem: a tractor's USB-serial adapter does get unplugged
mid-run. The transport logs it once (logger ``cropline.control.transport``), drops frames while the link is down,
retries every ``reconnect_interval_s`` and logs when it is back; the controller's watchdog puts the valve in
neutral meanwhile. Only a bad spec or a port that cannot be opened at the start is an error
(:class:`~cropline.errors.InputError`). ``send`` still raises ValueError for a message the wire cannot encode
(a caller's bug); :meth:`Transport.send_frame` sends bytes that are already encoded, and
:meth:`Transport.reconnect` brings a dropped link back on request without blocking (the hand-off,
:class:`cropline.offset.handoff.HandOff`, calls it after a failed send).
"""

from __future__ import annotations

import collections
import contextlib
import logging
import select
import socket
import time
from dataclasses import dataclass

from cropline.control.protocol import Message, StreamDecoder, encode
from cropline.errors import InputError

log = logging.getLogger(__name__)

SPEC_HELP = "use serial:PORT[@BAUD] (e.g. serial:/dev/ttyUSB0@115200), udp:HOST:PORT (e.g. udp:127.0.0.1:5005) or memory:"
DEFAULT_BAUD = 115_200
#: Longest time a serial write may block before the frame is dropped: a frame takes < 3 ms at 115 200 baud.
DEFAULT_WRITE_TIMEOUT_S = 0.05
DEFAULT_RECONNECT_INTERVAL_S = 0.5
_READ_CHUNK = 4096
#: The longest unfinished text line :meth:`Transport.read_lines` keeps between reads.
MAX_LINE_BYTES = 256


@dataclass
class TransportStats:
    """Counters for the log and the run report."""

    sent: int = 0
    dropped: int = 0  # frames not sent because the link was down or a write failed
    received: int = 0
    disconnects: int = 0
    reconnects: int = 0
    last_error: str = ""


class Transport:
    """Common surface: ``send(message) -> bool``, ``receive(timeout_s) -> list[Message]``, ``close()``.

    Subclasses implement ``_write(frame) -> bool`` and ``_read(timeout_s) -> bytes``.
    """

    spec: str = ""

    def __init__(self) -> None:
        self.decoder = StreamDecoder()
        self.stats = TransportStats()
        self._line_buffer = b""
        self._line_start = False  # whether the next line read begins at a line start (see read_lines)

    @property
    def connected(self) -> bool:
        return True

    def send(self, message: Message) -> bool:
        """Encode and send one message; False (and counted in ``stats.dropped``) when the link is down."""
        return self.send_frame(encode(message))

    def send_frame(self, frame: bytes) -> bool:
        """Send one encoded frame; False (and counted in ``stats.dropped``) when the link is down or the write
        failed. An ``OSError`` from the link is caught here too (counted, ``stats.last_error``)."""
        try:
            ok = bool(self._write(bytes(frame)))
        except OSError as exc:
            self.stats.last_error = str(exc)
            ok = False
        if ok:
            self.stats.sent += 1
        else:
            self.stats.dropped += 1
        return ok

    def reconnect(self) -> bool:
        """Try once, now, to bring a dropped link back (never blocks for long); True when the link is up."""
        return self.connected

    def receive(self, timeout_s: float = 0.0) -> list[Message]:
        """Messages that arrived (waiting up to ``timeout_s`` for the first bytes); never raises for link errors."""
        messages = self.decoder.feed(self._read(timeout_s))
        self.stats.received += len(messages)
        return messages

    def read_lines(self, timeout_s: float = 0.0) -> list[bytes]:
        """The complete text lines that arrived (waiting up to ``timeout_s`` for the first bytes), for a link that
        carries text instead of protocol frames (a gyro's rates); never raises for link errors. A line ends at
        ``\\n``; an unfinished one waits for the next read. A byte stream is joined mid-line (``0.125`` read from
        its ``25``): so the first line is dropped, and so is a line cut to its last :data:`MAX_LINE_BYTES`."""
        lines = (self._line_buffer + self._read(timeout_s)).split(b"\n")
        tail = lines.pop()
        self._line_buffer = tail[-MAX_LINE_BYTES:]
        if not self._line_start and lines:
            lines = lines[1:]  # the line the reading began in, or the rest of a cut one
            self._line_start = True
        if len(tail) > MAX_LINE_BYTES:
            self._line_start = False
        return lines

    def close(self) -> None:
        """Release the link; safe to call twice."""

    def _write(self, frame: bytes) -> bool:  # pragma: no cover - abstract
        raise NotImplementedError

    def _read(self, timeout_s: float) -> bytes:  # pragma: no cover - abstract
        raise NotImplementedError

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.spec!r})"


class MemoryTransport(Transport):
    """An in-process link: bytes written here are read by ``peer`` (itself for ``memory:``, a loopback).

    ``unplug()`` / ``plug()`` let tests and the simulator cut the link; ``inject(data)`` puts raw bytes (garbage,
    partial frames) into this end's receive queue.
    """

    def __init__(self, peer: MemoryTransport | None = None) -> None:
        super().__init__()
        self.spec = "memory:"
        self._inbox: collections.deque[bytes] = collections.deque()
        self.peer = peer if peer is not None else self
        self._plugged = True

    @property
    def connected(self) -> bool:
        return self._plugged

    def unplug(self) -> None:
        if self._plugged:
            self.stats.disconnects += 1
            log.warning("memory link unplugged; frames are dropped until it is plugged back")
        self._plugged = False

    def plug(self) -> None:
        if not self._plugged:
            self.stats.reconnects += 1
            log.info("memory link plugged back")
        self._plugged = True

    def inject(self, data: bytes) -> None:
        self._inbox.append(bytes(data))

    def _write(self, frame: bytes) -> bool:
        if not self._plugged:
            return False
        self.peer._inbox.append(frame)
        return True

    def _read(self, timeout_s: float) -> bytes:
        data = b"".join(self._inbox)
        self._inbox.clear()
        return data


def memory_pair() -> tuple[MemoryTransport, MemoryTransport]:
    """Two connected in-memory ends: (host, controller)."""
    host = MemoryTransport()
    controller = MemoryTransport(peer=host)
    host.peer = controller
    return host, controller


class UdpTransport(Transport):
    """One frame per datagram to ``host:port``; replies (status frames) are read from the same socket.

    UDP has no connection: a missing listener is not an error (the datagram is lost, as a cut cable would lose
    it). Use :meth:`listen` for the receiving end.
    """

    def __init__(self, host: str, port: int, *, bind: tuple[str, int] | None = None) -> None:
        super().__init__()
        self.spec = f"udp:{host}:{port}"
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise InputError(f"cannot resolve UDP host {host!r}: {exc}", field="--send", hint=SPEC_HELP) from None
        family, _, _, _, addr = infos[0]
        self._addr = addr
        self._family, self._bind = family, bind
        self._closed = False
        self._sock = self._new_socket()
        self._reply_to = None

    def _new_socket(self) -> socket.socket:
        sock = socket.socket(self._family, socket.SOCK_DGRAM)
        sock.setblocking(False)
        if self._bind is not None:
            try:
                sock.bind(self._bind)
            except OSError:
                sock.close()
                raise
        return sock

    def reconnect(self) -> bool:
        """Sender only: replace the socket (after e.g. ENETUNREACH or a closed descriptor); False when closed."""
        if self._addr is None:
            return not self._closed
        if self._closed:
            return False
        try:
            sock = self._new_socket()
        except OSError as exc:
            self.stats.last_error = str(exc)
            return False
        with contextlib.suppress(OSError):
            self._sock.close()
        self._sock = sock
        self.stats.reconnects += 1
        return True

    @classmethod
    def listen(cls, host: str, port: int) -> UdpTransport:
        """A receiving end bound to ``host:port`` (port 0 picks a free one; see :attr:`local_address`)."""
        t = cls.__new__(cls)
        Transport.__init__(t)
        t.spec = f"udp-listen:{host}:{port}"
        t._addr = None
        t._reply_to = None
        t._closed = False
        t._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        t._sock.setblocking(False)
        t._sock.bind((host, port))
        return t

    @property
    def local_address(self) -> tuple[str, int]:
        return self._sock.getsockname()[:2]

    def _write(self, frame: bytes) -> bool:
        if self._addr is None:
            return False
        try:
            self._sock.sendto(frame, self._addr)
            return True
        except OSError as exc:  # e.g. ENETUNREACH, or ECONNREFUSED reported from an earlier datagram
            self.stats.last_error = str(exc)
            log.warning("UDP send to %s failed: %s", self.spec, exc)
            return False

    def read_lines(self, timeout_s: float = 0.0) -> list[bytes]:
        """As :meth:`Transport.read_lines`, but a datagram is whole: its last line needs no ``\\n``."""
        return [line for datagram in self._datagrams(timeout_s) for line in datagram.split(b"\n")]

    def _read(self, timeout_s: float) -> bytes:
        return b"".join(self._datagrams(timeout_s))

    def _datagrams(self, timeout_s: float) -> list[bytes]:
        chunks = []
        try:
            ready, _, _ = select.select([self._sock], [], [], max(timeout_s, 0.0))
            while ready:
                data, sender = self._sock.recvfrom(_READ_CHUNK)
                if self._addr is None:  # a listener answers whoever last wrote to it
                    self._reply_to = sender
                chunks.append(data)
                ready, _, _ = select.select([self._sock], [], [], 0.0)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            self.stats.last_error = str(exc)
        return chunks

    def reply(self, message: Message) -> bool:
        """Listener only: send ``message`` back to whoever sent the last datagram."""
        addr = self._reply_to
        if addr is None:
            return False
        try:
            self._sock.sendto(encode(message), addr)
            return True
        except OSError:
            return False

    def close(self) -> None:
        self._closed = True
        self._sock.close()


class SerialTransport(Transport):
    """A serial port through pyserial, reconnecting after the port disappears.

    ``port`` is anything ``serial.serial_for_url`` accepts: ``/dev/ttyUSB0``, ``COM3``, ``loop://``. The port
    must open at construction (a typo should fail at once); later failures only log, drop frames and retry
    at most every ``reconnect_interval_s``.
    """

    def __init__(self, port: str, baudrate: int = DEFAULT_BAUD, *,
                 reconnect_interval_s: float = DEFAULT_RECONNECT_INTERVAL_S,
                 write_timeout_s: float = DEFAULT_WRITE_TIMEOUT_S, field: str = "--send") -> None:
        super().__init__()
        import serial  # pyserial is a core dependency; imported here so that `import transport` stays light

        self._serial_mod = serial
        self.port = port
        self.baudrate = baudrate
        self.spec = f"serial:{port}@{baudrate}"
        self.reconnect_interval_s = reconnect_interval_s
        self.write_timeout_s = write_timeout_s
        self._ser = None
        self._closed = False
        self._down_since: float | None = None
        self._next_try = 0.0
        try:
            self._ser = self._open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise InputError(f"cannot open serial port {port}: {exc}", field=field,
                             hint="check the cable and the port name (ls /dev/ttyUSB* /dev/ttyACM*) and that you "
                                  "may use it (group dialout)") from None

    def _open(self):
        return self._serial_mod.serial_for_url(self.port, baudrate=self.baudrate, timeout=0,
                                               write_timeout=self.write_timeout_s)

    @property
    def connected(self) -> bool:
        return self._ser is not None

    def _lost(self, exc: BaseException) -> None:
        self.stats.disconnects += 1
        self.stats.last_error = str(exc)
        self._down_since = time.monotonic()
        self._next_try = self._down_since + self.reconnect_interval_s
        log.warning("serial link %s lost (%s); dropping frames, retrying every %.1f s", self.spec, exc,
                    self.reconnect_interval_s)
        with contextlib.suppress(Exception):  # the port is already broken; closing it must not raise again
            self._ser.close()
        self._ser = None

    def _ensure_open(self) -> bool:
        if self._ser is not None:
            return True
        if self._closed:  # close() is final: a send after it is dropped, not a silent reopen
            return False
        now = time.monotonic()
        if now < self._next_try:
            return False
        self._next_try = now + self.reconnect_interval_s
        try:
            self._ser = self._open()
        except (self._serial_mod.SerialException, OSError, ValueError) as exc:
            self.stats.last_error = str(exc)
            return False
        self.stats.reconnects += 1
        down = now - (self._down_since or now)
        log.info("serial link %s back after %.1f s", self.spec, down)
        self.decoder.reset()  # bytes buffered before the drop belong to no frame that can still complete
        return True

    def _write(self, frame: bytes) -> bool:
        if not self._ensure_open():
            return False
        try:
            self._ser.write(frame)
            return True
        except self._serial_mod.SerialTimeoutException as exc:  # link up but nobody reads: drop this frame only
            self.stats.last_error = str(exc)
            return False
        except (self._serial_mod.SerialException, OSError, TypeError, AttributeError) as exc:
            # pyserial raises TypeError/AttributeError from a port object whose fd vanished mid-call
            self._lost(exc)
            return False

    def reconnect(self) -> bool:
        """Try to reopen the port now, ignoring the retry interval; True when it is open."""
        if self._ser is not None:
            return True
        self._next_try = 0.0
        return self._ensure_open()

    def _read(self, timeout_s: float) -> bytes:
        if not self._ensure_open():
            return b""
        try:
            deadline = time.monotonic() + max(timeout_s, 0.0)
            data = self._ser.read(self._ser.in_waiting or 0)
            while not data and time.monotonic() < deadline:
                time.sleep(min(0.002, max(deadline - time.monotonic(), 0.0)))
                data = self._ser.read(self._ser.in_waiting or 0)
            return data
        except (self._serial_mod.SerialException, OSError, TypeError) as exc:
            # pyserial raises TypeError from in_waiting on a port whose fd vanished
            self._lost(exc)
            return b""

    def close(self) -> None:
        self._closed = True
        if self._ser is not None:
            try:
                self._ser.close()
            finally:
                self._ser = None


def _parse_spec(spec: str, field: str, *, min_port: int = 1) -> tuple[str, str, int]:
    """``(kind, host or serial port, port or baud)`` of a link spec; :class:`InputError` naming ``field``."""
    kind, sep, rest = spec.partition(":")
    kind = kind.strip().lower()
    if not sep:
        raise InputError(f"link spec {spec!r} has no kind", field=field, hint=SPEC_HELP)
    if kind == "memory":
        return kind, "", 0
    if kind == "udp":
        host, sep, port_text = rest.rpartition(":")
        host = host.strip("[]")
        if not sep or not host or not port_text.isdigit() or not min_port <= int(port_text) < 65536:
            raise InputError(f"UDP spec {spec!r} needs HOST:PORT with PORT in {min_port}..65535", field=field,
                             hint=SPEC_HELP)
        return kind, host, int(port_text)
    if kind == "serial":
        port, sep, baud_text = rest.rpartition("@")
        if not sep:
            port, baud_text = rest, str(DEFAULT_BAUD)
        if not port:
            raise InputError(f"serial spec {spec!r} names no port", field=field, hint=SPEC_HELP)
        if not baud_text.isdigit() or int(baud_text) <= 0:
            raise InputError(f"serial spec {spec!r}: baud rate {baud_text!r} is not a positive integer",
                             field=field, hint=SPEC_HELP)
        return kind, port, int(baud_text)
    raise InputError(f"unknown link kind {kind!r} in {spec!r}", field=field, hint=SPEC_HELP)


def open_transport(spec: str, **kwargs) -> Transport:
    """Open a link from a spec string: ``serial:PORT[@BAUD]``, ``udp:HOST:PORT``, ``memory:``.

    ``HOST`` may be a name, an IPv4 address or a bracketed IPv6 address (``udp:[::1]:5005``); ``BAUD`` defaults to
    115 200. Keyword arguments go to the transport's constructor (e.g. ``reconnect_interval_s``).

    Raises:
        InputError: the spec is malformed, the host does not resolve, or the serial port does not open.
    """
    kind, where, number = _parse_spec(spec, "--send")
    if kind == "memory":
        return MemoryTransport()
    if kind == "udp":
        return UdpTransport(where, number, **kwargs)
    return SerialTransport(where, number, **kwargs)


def open_listener(spec: str, *, field: str = "--listen") -> Transport:
    """The receiving end of a link: ``udp:HOST:PORT`` bound there (PORT 0 picks a free one), ``serial:PORT[@BAUD]``
    (a serial line reads both ways), ``memory:`` (a loopback; :meth:`MemoryTransport.inject` feeds it).

    Raises:
        InputError: the spec is malformed (naming ``field``), or the address cannot be bound or the port opened.
    """
    kind, where, number = _parse_spec(spec, field, min_port=0)
    if kind == "memory":
        return MemoryTransport()
    if kind == "udp":
        try:
            return UdpTransport.listen(where, number)
        except (OSError, OverflowError) as exc:
            raise InputError(f"cannot listen on UDP {where}:{number}: {exc}", field=field, hint=SPEC_HELP) from None
    return SerialTransport(where, number, field=field)
