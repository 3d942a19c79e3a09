"""The cab display: one web page, served by the run's own process (``cropline offset ... --serve HOST:PORT``).

The page (``cab.html`` beside this module: plain HTML and JavaScript, no build step) shows the newest annotated
frame, an offset gauge with the safe band, the last 30 s of offset as a plot, state, speed, latency and the
hand-off's status. It asks the server with two long polls, each answered as soon as there is something newer:

* ``GET /frame.jpg?after=SEQ`` — the newest annotated frame as JPEG (headers ``X-Seq``, ``X-Frame-Index``);
* ``GET /records?after=SEQ`` — the offset records since ``SEQ`` (at most the last ``history_s`` seconds) and the
  run's status;
* ``GET /config.json`` — safe band, gauge range, history length.

The pipeline never waits for a viewer: :meth:`CabDisplay.frame` stores the newest frame and record under a lock
and returns; drawing and JPEG encoding happen in the server's threads (one per request, stdlib
:class:`~http.server.ThreadingHTTPServer`), once per frame however many viewers there are. A viewer slower than
the camera simply gets fewer frames; the controller gets them all.

There is no authentication: the server binds to loopback unless ``public=True`` (the CLI's ``--serve-public``).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlparse

import cv2
import numpy as np

from cropline.errors import InputError
from cropline.offset.run import RunObserver, RunSummary
from cropline.record.endpoint import LOOPBACK, is_loopback

WAIT_S = 2.0  # longest a long poll waits before answering "nothing new"
STOP_WAIT_S = 2.0  # longest the end of a run waits for the requests being answered


def _num(text) -> float | None:
    if text in ("", None):
        return None
    v = float(text)
    return v if math.isfinite(v) else None


class _CountingServer(ThreadingHTTPServer):
    """The threading HTTP server, counting the requests it has accepted and not yet answered (``count(+1)`` in the
    accepting thread, before the handler thread starts, so that a request accepted before ``shutdown()`` is
    always counted; ``count(−1)`` when its thread ends), so that :meth:`CabDisplay.stop` can let them finish."""

    daemon_threads = True

    def __init__(self, address, handler, cond: threading.Condition, count) -> None:
        self._cond, self._count_step = cond, count
        super().__init__(address, handler)

    def process_request(self, request, client_address) -> None:
        with self._cond:
            self._count_step(+1)
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._done()
            raise

    def process_request_thread(self, request, client_address) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._done()

    def _done(self) -> None:
        with self._cond:
            self._count_step(-1)
            self._cond.notify_all()


class CabDisplay(RunObserver):
    """Observer that serves the cab page (see the module docstring); the server starts at construction.

    ``port=0`` picks a free port (:attr:`url` says which). ``safe_band_mm``: the band drawn green on the gauge
    and the plot. ``handoff_stats``: a callable returning the hand-off's statistics (``HandOff.stats``), asked
    from the server thread only.
    """

    name = "cab display"

    def __init__(self, host: str = LOOPBACK, port: int = 8080, *, public: bool = False, safe_band_mm: float = 20.0,
                 gauge_range_mm: float = 100.0, history_s: float = 30.0, quality: int = 70,
                 handoff_stats=None) -> None:
        if not public and not is_loopback(host):
            raise InputError(f"--serve {host}:{port} is not a loopback address; the page has no authentication",
                             field="--serve", hint="add --serve-public to serve it to the network anyway")
        self.safe_band_mm, self.gauge_range_mm, self.history_s = safe_band_mm, gauge_range_mm, history_s
        self.quality = int(quality)
        self.handoff_stats = handoff_stats
        self._cond = threading.Condition()
        self._seq = 0
        self._latest = None  # (seq, image, result)
        self._records: deque[dict] = deque()
        self._jpeg: tuple[int, int, bytes] = (0, -1, b"")  # (seq, frame index, bytes)
        self._encode_lock = threading.Lock()
        self.model = None
        self.implement_xy_tractor_mm = (0.0, 0.0)
        self.run: dict = {"status": "waiting", "source": "", "speed_kmh": None, "fps": None}
        self.frames_served = 0
        self.encode_ms: list[float] = []
        self._page = resources.files("cropline.record").joinpath("cab.html").read_bytes()
        self._in_flight = 0  # requests being answered (under self._cond)
        self.httpd = _CountingServer((host, port), self._handler(), self._cond, self._count)
        self.host, self.port = host, int(self.httpd.server_address[1])
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="cab-display", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    # --- the pipeline's side: store and return ------------------------------------------------------------------

    def start(self, info: dict) -> None:
        config = info.get("config") or {}
        speed = config.get("speed_mps")
        imp = config.get("implement_xy_tractor_mm") or (0.0, 0.0)
        with self._cond:
            self.model = info.get("camera")
            self.implement_xy_tractor_mm = (float(imp[0]), float(imp[1]))
            self.run.update(status="running", source=str(info.get("source", "")), fps=info.get("fps"),
                            speed_kmh=None if speed is None else speed * 3.6, mode=config.get("mode", ""))

    def frame(self, image_bgr: np.ndarray | None, result, row: dict) -> None:
        record = {"frame": int(row["frame"]), "time_s": float(row["time_s"]), "offset_mm": _num(row["offset_mm"]),
                  "offset_text": row["offset_mm"], "heading_deg": _num(row["heading_deg"]),
                  "confidence": _num(row["confidence"]), "state": row["state"], "status": row["status"],
                  "plants": int(row["plants"]), "rows": int(row["rows"]), "t_total_ms": _num(row["t_total_ms"]),
                  "t_capture_to_handoff_ms": _num(row["t_capture_to_handoff_ms"]),
                  "t_handoff_ms": _num(row["t_handoff_ms"]), "wall_s": time.time()}
        with self._cond:
            self._seq += 1
            record["seq"] = self._seq
            self._latest = (self._seq, image_bgr, result)
            self._records.append(record)
            while self._records and record["time_s"] - self._records[0]["time_s"] > self.history_s:
                self._records.popleft()
            self._cond.notify_all()

    def close(self, summary: RunSummary) -> None:
        with self._cond:
            self.run["status"] = "finished"
            self._cond.notify_all()
        med = float(np.median(self.encode_ms)) if self.encode_ms else math.nan
        summary.extra["cab_display"] = {"url": self.url, "frames_served": self.frames_served,
                                        "encode_ms_p50": med}
        self.stop()

    def _count(self, step: int) -> None:
        """Called by the server under ``self._cond``: a request accepted (+1) or answered (−1)."""
        self._in_flight += step

    def stop(self) -> None:
        if self.httpd is not None:
            self.httpd.shutdown()  # no new requests
            # the ones being answered finish first (their long polls were woken by "finished"): the handler threads
            # are daemons, and a viewer's last poll was otherwise cut by the exit (connection reset) instead of
            # reading that the run had finished. Bounded: a stuck client cannot hold the run's end.
            deadline = time.monotonic() + STOP_WAIT_S
            with self._cond:
                while self._in_flight and (left := deadline - time.monotonic()) > 0:
                    self._cond.wait(left)
            self.httpd.server_close()
            self.httpd = None

    # --- the server's side ---------------------------------------------------------------------------------------

    def _wait_newer(self, after: int) -> int:
        deadline = time.monotonic() + WAIT_S
        with self._cond:
            while self._seq <= after and self.run["status"] != "finished":
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            return self._seq

    def records_since(self, after: int) -> dict:
        self._wait_newer(after)
        with self._cond:
            recs = [r for r in self._records if r["seq"] > after]
            run = dict(self.run, seq=self._seq)
        handoff = None
        if self.handoff_stats is not None:
            try:
                s = self.handoff_stats()
                handoff = {k: s.get(k) for k in ("sent", "dropped", "do_not_act", "reconnects", "link", "last_error")}
            except Exception as exc:  # noqa: BLE001 - a racing read; say so, try again next poll
                handoff = {"error": f"{type(exc).__name__}"}
        run["handoff"] = handoff
        return {"records": recs, "run": run}

    def jpeg_after(self, after: int) -> tuple[int, int, bytes] | None:
        self._wait_newer(after)
        with self._cond:
            latest = self._latest
        if latest is None or latest[0] <= after:
            return None
        with self._encode_lock:  # one encoding per frame, however many viewers
            if self._jpeg[0] != latest[0]:
                seq, image, result = latest
                t0 = time.perf_counter()
                jpeg = self._encode(image, result)
                self.encode_ms.append((time.perf_counter() - t0) * 1000)
                del self.encode_ms[:-500]
                self._jpeg = (seq, result.index, jpeg)
            self.frames_served += 1
            return self._jpeg

    def _encode(self, image, result) -> bytes:
        from cropline.offset.draw import annotate

        if image is None:
            image = np.zeros((480, 640, 3), np.uint8)
        canvas = annotate(image, result, self.model, implement_xy_tractor_mm=self.implement_xy_tractor_mm)
        ok, buf = cv2.imencode(".jpg", canvas, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        return buf.tobytes() if ok else b""

    def _handler(self):
        display = self

        class Handler(BaseHTTPRequestHandler):
            server_version = "cropline-cab"

            def log_message(self, *args) -> None:  # quiet: the run's own output matters in the cab
                pass

            def _send(self, status: int, body: bytes, ctype: str, headers: dict | None = None) -> None:
                self.send_response(status)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                for k, v in (headers or {}).items():
                    self.send_header(k, str(v))
                self.end_headers()
                if self.command != "HEAD":
                    self.wfile.write(body)

            def do_GET(self) -> None:  # noqa: N802 - the stdlib's name
                url = urlparse(self.path)
                q = parse_qs(url.query)
                try:
                    after = int(q.get("after", ["0"])[0])
                except ValueError:
                    after = 0
                try:
                    if url.path in ("/", "/index.html"):
                        self._send(200, display._page, "text/html; charset=utf-8")
                    elif url.path == "/config.json":
                        body = {"safe_band_mm": display.safe_band_mm, "gauge_range_mm": display.gauge_range_mm,
                                "history_s": display.history_s}
                        self._send(200, json.dumps(body).encode(), "application/json")
                    elif url.path == "/records":
                        body = json.dumps(display.records_since(after), allow_nan=False).encode()
                        self._send(200, body, "application/json")
                    elif url.path == "/frame.jpg":
                        got = display.jpeg_after(after)
                        if got is None:
                            self._send(HTTPStatus.NO_CONTENT, b"", "image/jpeg")
                        else:
                            seq, index, jpeg = got
                            self._send(200, jpeg, "image/jpeg", {"X-Seq": seq, "X-Frame-Index": index})
                    else:
                        self._send(404, b"not found\n", "text/plain")
                except (BrokenPipeError, ConnectionResetError):
                    pass

            do_HEAD = do_GET  # noqa: N815

        return Handler
