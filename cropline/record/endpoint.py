"""``[HOST:]PORT`` for the live servers (``--foxglove``, ``--serve``), loopback unless asked otherwise."""

from __future__ import annotations

import ipaddress
import socket

import click

LOOPBACK = "127.0.0.1"


def parse_host_port(text: str, default_host: str = LOOPBACK) -> tuple[str, int]:
    """``"8765"`` → ``("127.0.0.1", 8765)``; ``"0.0.0.0:8080"``; ``"[::1]:8080"``. Port 0 picks a free port."""
    text = text.strip()
    if text.startswith("["):  # [v6]:port
        host, _, port = text[1:].partition("]:")
    elif text.count(":") == 1:
        host, port = text.split(":")
    elif ":" not in text:
        host, port = default_host, text
    else:
        raise ValueError(f"{text!r}: write an IPv6 address as [ADDR]:PORT")
    host = host or default_host
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{text!r}: the port must be a number in [0, 65535]")
    return host, int(port)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) resolves only to loopback addresses."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        addrs = {info[4][0] for info in socket.getaddrinfo(host, None)}
    except OSError:
        return False
    return bool(addrs) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addrs)


class HostPort(click.ParamType):
    """A click type for ``[HOST:]PORT``: a ``(host, port)`` tuple."""

    name = "[HOST:]PORT"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        try:
            return parse_host_port(str(value))
        except ValueError as exc:
            self.fail(str(exc), param, ctx)
