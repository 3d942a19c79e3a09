"""Overlap the run's stages: a reader thread ahead of the pipeline, a writer thread behind it.

The pipeline (detect → fit → filter → hand-off) runs in the caller's thread and is never blocked by I/O:

* :class:`FrameReader` decodes (or captures) in its own thread. For a file every frame is kept (a bounded queue:
  the reader waits for the pipeline); for a live source only the newest frame is kept, the ones the pipeline could
  not take in time are counted as dropped (a camera does not wait, and an old frame is ground already passed).
  ``play_fps`` turns a file into a live source paced at that rate (for testing the live path on a recording).
* :class:`BackgroundWriter` runs the slow per-frame side work (drawing and encoding the annotated video, viewers)
  off the hot path, through a bounded queue; when it falls behind it drops *its* frames, never the pipeline's.

OpenCV's decode/encode and most numpy/cv2 kernels release the GIL, so threads overlap on a small CPU.
Each frame gets ``capture_s`` (``time.perf_counter()`` when its pixels were read), so latency is measured from
capture to hand-off.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from cropline.sources import Frame, FrameSource

_END = object()


@dataclass
class TimedFrame:
    frame: Frame
    capture_s: float  # perf_counter at capture (decode start)


class FrameReader:
    """Iterate over ``source`` from a background thread (see the module docstring)."""

    def __init__(self, source: FrameSource, *, live: bool | None = None, play_fps: float | None = None,
                 max_frames: int | None = None, queue_size: int = 4) -> None:
        self.source = source
        self.play_fps = play_fps
        self.live = bool(getattr(source, "live", False)) if live is None else live
        self.live = self.live or play_fps is not None
        self.max_frames = max_frames
        self.dropped = 0
        self.read = 0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._queue: queue.Queue = queue.Queue(maxsize=1 if self.live else queue_size)
        self._thread = threading.Thread(target=self._run, name="cropline-reader", daemon=True)

    def _put(self, item) -> None:
        if self.live and item is not _END:
            try:  # keep only the newest: drop the waiting frame
                self._queue.get_nowait()
                self.dropped += 1
            except queue.Empty:
                pass
            self._queue.put_nowait(item)
            return
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def _run(self) -> None:
        t_start = time.perf_counter()
        try:
            for n, frame in enumerate(self.source):
                if self._stop.is_set() or (self.max_frames is not None and n >= self.max_frames):
                    break
                now = time.perf_counter()
                if self.play_fps is not None:  # pace a recording like a camera
                    due = t_start + n / self.play_fps
                    if due > now:
                        time.sleep(due - now)
                    now = time.perf_counter()
                    frame = Frame(frame.index, now - t_start, frame.image_bgr, frame.name, frame.error,
                                  frame.decode_ms)
                self.read += 1
                self._put(TimedFrame(frame, now - frame.decode_ms / 1000.0))
        except BaseException as exc:  # handed to the consumer, which raises it in its own thread
            self.error = exc
        finally:
            self._put(_END)

    def __iter__(self) -> Iterator[TimedFrame]:
        self._thread.start()
        while True:
            item = self._queue.get()
            if item is _END:
                break
            if not self.live:  # a file has no capture clock: latency counts from when the pipeline takes it
                item.capture_s = time.perf_counter() - item.frame.decode_ms / 1000.0
            yield item
        self._thread.join(timeout=1.0)
        if self.error is not None:
            raise self.error

    def stop(self) -> None:
        self._stop.set()
        while True:  # unblock a reader waiting on a full queue
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


class BackgroundWriter:
    """Call ``work(item)`` for each submitted item in a thread; drops items when ``max_pending`` are waiting.

    ``drop=False`` makes :meth:`submit` wait instead (a file run keeps every annotated frame).
    """

    def __init__(self, work: Callable[[object], None], *, max_pending: int = 8, drop: bool = False) -> None:
        self.work = work
        self.drop = drop
        self.dropped = 0
        self.error: BaseException | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=max_pending)
        self._thread = threading.Thread(target=self._run, name="cropline-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _END:
                return
            if self.error is not None:
                continue
            try:
                self.work(item)
            except BaseException as exc:  # reported by close(); the pipeline goes on
                self.error = exc

    def submit(self, item: object) -> None:
        if self.drop:
            try:
                self._queue.put_nowait(item)
            except queue.Full:
                self.dropped += 1
        else:
            self._queue.put(item)

    def close(self) -> None:
        self._queue.put(_END)
        self._thread.join()
