"""Transports: in-memory loop, UDP on 127.0.0.1, serial on a pty pair (including unplug and reconnect)."""

from __future__ import annotations

import logging
import os
import time

import pytest

from cropline.control.protocol import OffsetMessage, StatusMessage, StreamDecoder, encode
from cropline.control.transport import (
    MemoryTransport,
    SerialTransport,
    UdpTransport,
    memory_pair,
    open_transport,
)
from cropline.errors import InputError


def test_memory_loopback_and_pair() -> None:
    loop = open_transport("memory:")
    assert isinstance(loop, MemoryTransport)
    assert loop.send(OffsetMessage(offset_mm=-4.5, seq=3))
    assert [m.seq for m in loop.receive()] == [3]
    host, ctrl = memory_pair()
    host.send(OffsetMessage(offset_mm=1.0, seq=1))
    ctrl.send(StatusMessage(seq=9, ack_seq=1))
    assert [m.seq for m in ctrl.receive()] == [1]
    assert [m.seq for m in host.receive()] == [9]


def test_memory_unplug_drops_and_counts() -> None:
    host, ctrl = memory_pair()
    host.unplug()
    assert host.send(OffsetMessage(offset_mm=1.0, seq=1)) is False
    host.plug()
    assert host.send(OffsetMessage(offset_mm=2.0, seq=2))
    assert [m.seq for m in ctrl.receive()] == [2]
    assert (host.stats.sent, host.stats.dropped, host.stats.disconnects, host.stats.reconnects) == (1, 1, 1, 1)


def test_memory_receive_resyncs_after_injected_garbage() -> None:
    host, ctrl = memory_pair()
    ctrl.inject(b"\x00\xa5\x5a\x01garbage")
    host.send(OffsetMessage(offset_mm=3.0, seq=7))
    assert [m.seq for m in ctrl.receive()] == [7]


@pytest.mark.parametrize("spec, words", [
    ("bogus", "no kind"),
    ("tcp:1.2.3.4:5", "unknown link kind"),
    ("udp:127.0.0.1", "HOST:PORT"),
    ("udp:127.0.0.1:0", "HOST:PORT"),
    ("udp:127.0.0.1:99999", "HOST:PORT"),
    ("serial:@115200", "names no port"),
    ("serial:/dev/ttyUSB0@fast", "not a positive integer"),
])
def test_bad_specs_are_input_errors(spec: str, words: str) -> None:
    with pytest.raises(InputError, match=words) as exc:
        open_transport(spec)
    assert exc.value.exit_code == 2
    assert "serial:" in str(exc.value)  # the hint lists the valid forms


def test_missing_serial_port_is_a_clear_input_error(tmp_path) -> None:
    with pytest.raises(InputError, match="cannot open serial port"):
        open_transport(f"serial:{tmp_path / 'ttyNOPE'}@115200")


def test_udp_round_trip_on_localhost() -> None:
    rx = UdpTransport.listen("127.0.0.1", 0)
    host, port = rx.local_address
    tx = open_transport(f"udp:{host}:{port}")
    try:
        for k in range(3):
            assert tx.send(OffsetMessage(offset_mm=float(k), seq=k))
        got = []
        deadline = time.monotonic() + 2.0
        while len(got) < 3 and time.monotonic() < deadline:
            got += rx.receive(timeout_s=0.1)
        assert [m.seq for m in got] == [0, 1, 2]
        assert rx.reply(StatusMessage(seq=1, ack_seq=2))
        back = []
        deadline = time.monotonic() + 2.0
        while not back and time.monotonic() < deadline:
            back = tx.receive(timeout_s=0.1)
        assert back[0].ack_seq == 2
    finally:
        tx.close()
        rx.close()


def test_udp_without_listener_does_not_raise() -> None:
    tx = open_transport("udp:127.0.0.1:9")  # discard port: nobody listens
    try:
        for k in range(3):
            tx.send(OffsetMessage(offset_mm=0.0, seq=k))  # may be True (sent) or False (ICMP refused): no raise
        assert tx.receive(timeout_s=0.01) == []
    finally:
        tx.close()


def _read_all(fd: int, n_frames: int, timeout_s: float = 2.0) -> list:
    d = StreamDecoder()
    got: list = []
    deadline = time.monotonic() + timeout_s
    os.set_blocking(fd, False)
    while len(got) < n_frames and time.monotonic() < deadline:
        try:
            got += d.feed(os.read(fd, 4096))
        except BlockingIOError:
            time.sleep(0.005)
    return got


def test_serial_over_pty_unplug_and_reconnect(tmp_path, caplog) -> None:
    master, slave = os.openpty()
    link = tmp_path / "ttyFAKE"
    link.symlink_to(os.ttyname(slave))
    tx = open_transport(f"serial:{link}@115200", reconnect_interval_s=0.05)
    assert isinstance(tx, SerialTransport)
    try:
        assert tx.send(OffsetMessage(offset_mm=1.5, seq=1))
        assert [m.seq for m in _read_all(master, 1)] == [1]
        # controller → host direction
        os.write(master, encode(StatusMessage(seq=5, ack_seq=1)))
        time.sleep(0.05)
        assert [m.seq for m in tx.receive(timeout_s=0.2)] == [5]

        # unplug mid-run: the device side disappears
        os.close(master)
        os.close(slave)
        link.unlink()
        with caplog.at_level(logging.WARNING, logger="cropline.control.transport"):
            results = [tx.send(OffsetMessage(offset_mm=2.0, seq=2 + k)) for k in range(5)]
        assert results == [False] * 5
        assert not tx.connected and tx.stats.disconnects == 1 and tx.stats.dropped == 5
        assert "lost" in caplog.text and "retrying" in caplog.text
        assert tx.receive(timeout_s=0.0) == []  # reading a dead link does not raise either

        # plug a new adapter in under the same name: the transport finds it again
        master, slave = os.openpty()
        link.symlink_to(os.ttyname(slave))
        time.sleep(0.06)
        with caplog.at_level(logging.INFO, logger="cropline.control.transport"):
            assert tx.send(OffsetMessage(offset_mm=3.0, seq=10))
        assert tx.stats.reconnects == 1 and "back after" in caplog.text
        assert [m.seq for m in _read_all(master, 1)] == [10]
    finally:
        tx.close()
        for fd in (master, slave):
            try:
                os.close(fd)
            except OSError:
                pass


def test_serial_loop_url() -> None:
    tx = open_transport("serial:loop://@9600")
    try:
        tx.send(OffsetMessage(offset_mm=-7.25, seq=42))
        got = tx.receive(timeout_s=0.2)
        assert [(m.seq, m.offset_mm) for m in got] == [(42, -7.25)]
    finally:
        tx.close()


def test_send_frame_counts_an_oserror_instead_of_raising() -> None:
    class Broken(MemoryTransport):
        def _write(self, frame: bytes) -> bool:
            raise OSError(19, "No such device")

    tx = Broken()
    assert tx.send(OffsetMessage(offset_mm=1.0)) is False
    assert tx.stats.dropped == 1 and "No such device" in tx.stats.last_error


def test_udp_reconnect_replaces_a_dead_socket_but_not_after_close() -> None:
    rx = UdpTransport.listen("127.0.0.1", 0)
    tx = open_transport(f"udp:127.0.0.1:{rx.local_address[1]}")
    try:
        tx._sock.close()
        assert tx.send(OffsetMessage(offset_mm=1.0, seq=1)) is False
        assert tx.reconnect() is True and tx.stats.reconnects == 1
        assert tx.send(OffsetMessage(offset_mm=2.0, seq=2)) is True
        deadline = time.monotonic() + 2.0
        got = []
        while not got and time.monotonic() < deadline:
            got = rx.receive(0.05)
        assert [m.seq for m in got] == [2]
    finally:
        tx.close()
        rx.close()
    assert tx.reconnect() is False


def test_serial_after_close_stays_closed() -> None:
    tx = open_transport("serial:loop://@9600")
    tx.close()
    assert tx.send(OffsetMessage(offset_mm=1.0)) is False
    assert tx.reconnect() is False and not tx.connected


def test_text_lines_from_a_byte_stream_start_at_a_line_start() -> None:
    """``read_lines`` on a byte stream (serial, memory): the line the reading began in is dropped (``0.125`` read
    from its ``25`` must not become 25 °/s), an unfinished line waits for its newline, and a line cut to its last
    ``MAX_LINE_BYTES`` is dropped too; a UDP datagram is whole, its last line needing no newline."""
    import socket

    from cropline.control.transport import MAX_LINE_BYTES, MemoryTransport, open_listener

    link = MemoryTransport()
    link.inject(b"25\n0.5\n1.5")
    assert link.read_lines() == [b"0.5"]
    link.inject(b"\n")
    assert link.read_lines() == [b"1.5"]
    link.inject(b"9" * (MAX_LINE_BYTES + 50))
    assert link.read_lines() == []
    link.inject(b"12.5\n-7\n")
    assert link.read_lines() == [b"-7"]
    udp = open_listener("udp:127.0.0.1:0")
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(b"0.25", udp.local_address)
            tx.sendto(b"1\n2\n", udp.local_address)
        got = []
        for _ in range(100):
            got += [line for line in udp.read_lines(0.05) if line]
            if len(got) >= 3:
                break
        assert got == [b"0.25", b"1", b"2"]
    finally:
        udp.close()
