"""The run's channels live in Foxglove, through the Foxglove SDK's WebSocket server (``--foxglove [HOST:]PORT``).

The same channels and messages as the MCAP log (:mod:`cropline.record.messages`), JSON under JSON schemas. In
Foxglove: *Open connection* → *Foxglove WebSocket* → ``ws://HOST:PORT``. The SDK's server runs in its own
(native) thread and drops the oldest messages for a client that falls behind; :meth:`FoxgloveLive.frame` only
hands over bytes, and encodes nothing when no client is subscribed. The calibration and the camera transform
are sent again every ``static_every_s`` seconds so a client that connects mid-run gets them.

The ``foxglove-sdk`` package (extra ``[foxglove]``) is imported only when the server starts.
"""

from __future__ import annotations

import time

import numpy as np

from cropline.errors import DependencyError
from cropline.offset.run import RunObserver, RunSummary
from cropline.record.endpoint import LOOPBACK
from cropline.record.messages import CHANNELS, TOPIC_IMAGE, RunEncoder, schema_bytes


def _import_foxglove():
    try:
        import foxglove
    except ImportError as exc:
        raise DependencyError("--foxglove needs the Foxglove SDK: pip install 'cropline[foxglove]' "
                              "(the foxglove-sdk package)") from exc
    return foxglove


class FoxgloveLive(RunObserver):
    """Observer that serves the run's channels over Foxglove's WebSocket protocol.

    The server starts at construction (so the CLI can print its address before the first frame);
    ``port=0`` picks a free port (:attr:`port` says which).
    """

    name = "foxglove live"

    def __init__(self, host: str = LOOPBACK, port: int = 8765, *, encoder: RunEncoder | None = None,
                 every: int = 1, quality: int = 75, static_every_s: float = 1.0) -> None:
        fg = _import_foxglove()
        self.encoder = encoder or RunEncoder(every=every, quality=quality)
        self.context = fg.Context()  # its own context: nothing else the process logs goes out here
        self.server = fg.start_server(name="cropline", host=host, port=port, context=self.context)
        self.host, self.port = host, int(self.server.port)
        self._channels = {}
        for topic, schema_name in CHANNELS.items():
            schema = fg.Schema(name=schema_name, encoding="jsonschema", data=schema_bytes(schema_name))
            self._channels[topic] = fg.Channel(topic, schema=schema, message_encoding="json", context=self.context)
        self.static_every_s = static_every_s
        self._last_static = 0.0
        self.sent = 0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self, info: dict) -> None:
        self.encoder.start(info)

    def _send_static(self) -> None:
        now = time.monotonic()
        if now - self._last_static >= self.static_every_s:
            self._last_static = now
            t_ns = time.time_ns()
            for topic, data in self.encoder.static:
                self._channels[topic].log(data, log_time=t_ns)

    def frame(self, image_bgr: np.ndarray | None, result, row: dict) -> None:
        if not any(ch.has_sinks() for ch in self._channels.values()):
            return  # no client subscribed: encode nothing
        self._send_static()
        if not self._channels[TOPIC_IMAGE].has_sinks():
            image_bgr = None  # nobody watches the camera: skip the JPEG
        fm = self.encoder.frame(image_bgr, result, row)
        for topic, data in fm.messages:
            ch = self._channels[topic]
            if ch.has_sinks():
                ch.log(data, log_time=fm.t_ns)
                self.sent += 1

    def close(self, summary: RunSummary) -> None:
        summary.extra["foxglove"] = {"url": self.url, "messages_sent": self.sent}
        self.stop()

    def stop(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None
