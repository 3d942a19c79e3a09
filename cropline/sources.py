"""Frame sources: a video file, a folder of images, an OpenCV camera, or a RealSense D435.

Every source yields :class:`Frame` objects with a capture time in seconds. A frame that cannot be decoded comes
through with ``image_bgr = None`` and an ``error`` so the pipeline can mark it and go on; a source that cannot be
opened at all raises :class:`~cropline.errors.InputError` at once.

Fail-safe rules:

* **Time.** A frame rate from a video's metadata (or a camera driver) is trusted only in
  [:data:`MIN_PLAUSIBLE_FPS`, :data:`MAX_PLAUSIBLE_FPS`] = [1, 1000] fps; outside it (0, NaN, 1e-10, 100 000)
  the source uses the ``fps`` you gave, else :data:`DEFAULT_FPS`, and says so in :attr:`FrameSource.warnings`.
  An ``fps`` you give must be finite and in (0, 1000]. Frame times are strictly increasing: a live source whose
  clock gives a time that is not finite or not after the previous frame's gets ``previous + 1/fps`` instead
  (counted, and warned once). Forward jumps are kept: a stalled camera *should* look like lost time.
* **No hangs.** Only a regular file is opened as a video. A FIFO, a socket, a block device or a character device
  would block the decoder forever (or stream ``/dev/zero``), so :func:`open_source` refuses them with
  :class:`~cropline.errors.InputError` before opening anything — except a character device named
  ``/dev/videoN`` (after following links, e.g. ``/dev/v4l/by-id/...``), which is opened as a camera.
"""

from __future__ import annotations

import math
import os
import re
import stat
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from cropline.errors import InputError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
DEFAULT_FPS = 30.0
#: Frame rates a video's metadata or a camera driver may report and be believed (fps). Field cameras run at
#: 5–120 fps; high-speed ones at a few hundred. Anything outside is a broken container or driver.
MIN_PLAUSIBLE_FPS, MAX_PLAUSIBLE_FPS = 1.0, 1000.0
_VIDEO_DEVICE = re.compile(r"/dev/video\d+")


def plausible_fps(value: object) -> bool:
    """True for a number in [:data:`MIN_PLAUSIBLE_FPS`, :data:`MAX_PLAUSIBLE_FPS`]."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return False
    return math.isfinite(v) and MIN_PLAUSIBLE_FPS <= v <= MAX_PLAUSIBLE_FPS


def _given_fps(fps: float | None) -> float | None:
    """An ``fps`` the user gave: ``None``, or a finite number in (0, MAX_PLAUSIBLE_FPS]; else InputError."""
    if fps is None:
        return None
    try:
        v = float(fps)
    except (TypeError, ValueError):
        raise InputError(f"frame rate {fps!r} is not a number", field="--fps") from None
    if not (math.isfinite(v) and 0 < v <= MAX_PLAUSIBLE_FPS):
        raise InputError(f"frame rate {fps!r} fps is outside (0, {MAX_PLAUSIBLE_FPS:g}]", field="--fps")
    return v


def _choose_fps(reported: object, given: float | None, what: str) -> tuple[float, str | None]:
    """``(fps, warning)``: ``given`` if set, else ``reported`` if plausible, else :data:`DEFAULT_FPS`."""
    if plausible_fps(reported):
        return (given if given is not None else float(reported)), None
    use = given if given is not None else DEFAULT_FPS
    source = "--fps" if given is not None else "the default"
    return use, (f"{what} reports {reported!r} fps, outside the plausible {MIN_PLAUSIBLE_FPS:g}-"
                 f"{MAX_PLAUSIBLE_FPS:g} fps; frames are timed at {use:g} fps ({source})")


def _is_video_device(path: Path) -> bool:
    return bool(_VIDEO_DEVICE.fullmatch(str(path)) or _VIDEO_DEVICE.fullmatch(os.path.realpath(path)))


def check_openable(path: Path) -> str:
    """``"file"`` for a regular file, ``"camera"`` for a ``/dev/videoN`` character device; InputError otherwise.

    Uses ``os.stat`` only (which never blocks on a FIFO), so a FIFO, socket or device node is refused before
    anything tries to read it.
    """
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise InputError("no such video file, image folder or camera", path=path) from None
    except OSError as exc:
        raise InputError(f"cannot inspect this path: {exc.strerror or exc}", path=path) from None
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISCHR(mode) and _is_video_device(Path(path)):
        return "camera"
    kind = ("a named pipe (FIFO)" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode)
            else "a block device" if stat.S_ISBLK(mode) else "a character device" if stat.S_ISCHR(mode)
            else "a directory" if stat.S_ISDIR(mode) else "not a regular file")
    raise InputError(f"this is {kind}, not a video file; reading it could block forever, so it is not opened",
                     path=path, hint="give a video file, an image folder, a camera index (0) or /dev/videoN")


class _FrameClock:
    """Makes a live source's frame times finite and strictly increasing (see the module docstring)."""

    def __init__(self, source: FrameSource) -> None:
        self.source = source
        self.last: float | None = None
        self.fixed = 0

    def __call__(self, t: float) -> float:
        if not math.isfinite(t) or (self.last is not None and t <= self.last):
            self.fixed += 1
            if self.fixed == 1:
                self.source.warnings.append(f"{self.source.description}: a frame time ({t!r} s) was not finite or "
                                            "not after the previous frame's; such frames are timed 1/fps after it")
            t = 0.0 if self.last is None else self.last + 1.0 / self.source.fps
        self.last = t
        return t


@dataclass(frozen=True)
class Frame:
    """One frame. ``image_bgr`` is ``(H, W, 3)`` uint8, or ``None`` when it could not be decoded."""

    index: int
    time_s: float
    image_bgr: np.ndarray | None
    name: str = ""
    error: str = ""
    decode_ms: float = 0.0


class FrameSource:
    """Base class: iterate to get frames; ``len()`` is the frame count when known (else 0).

    ``warnings`` lists what the source had to correct (an implausible frame rate, a clock that ran backwards, a
    decode that stopped early) for the run's summary; it may grow while frames are read. ``live`` is True for
    cameras (frames arrive in real time).
    """

    fps: float = DEFAULT_FPS
    description: str = ""
    live: bool = False

    @property
    def warnings(self) -> list[str]:
        if "_warnings" not in self.__dict__:
            self.__dict__["_warnings"] = []
        return self.__dict__["_warnings"]

    @warnings.setter
    def warnings(self, value: list[str]) -> None:
        self.__dict__["_warnings"] = list(value)

    def __iter__(self) -> Iterator[Frame]:
        raise NotImplementedError

    def __len__(self) -> int:
        return 0

    def close(self) -> None:
        """Release the device or file."""


class VideoFileSource(FrameSource):
    def __init__(self, path: Path, fps: float | None = None) -> None:
        self.path = path = Path(path)
        given = _given_fps(fps)
        if check_openable(path) != "file":
            raise InputError("this is a camera device; open it with open_source() or CameraSource", path=path)
        self.cap = cv2.VideoCapture(str(path))
        if not self.cap.isOpened():
            raise InputError("cannot open this video (missing, not a video, or a codec OpenCV's FFMPEG lacks)",
                             path=path, hint="try converting it: ffmpeg -i IN -c:v mjpeg OUT.avi")
        ok, first = self.cap.read()
        if not ok or first is None:
            self.cap.release()
            raise InputError("the video opened but no frame could be decoded", path=path)
        self._first = first
        self.fps, warning = _choose_fps(self.cap.get(cv2.CAP_PROP_FPS), given, f"video {path.name}")
        if warning:
            self.warnings.append(warning)
        count = self.cap.get(cv2.CAP_PROP_FRAME_COUNT)
        self.count = int(count) if isinstance(count, int | float) and math.isfinite(count) and count > 0 else 0
        self.description = f"video {path.name}: {first.shape[1]}x{first.shape[0]} @ {self.fps:g} fps"

    def __len__(self) -> int:
        return max(self.count, 0)

    def __iter__(self) -> Iterator[Frame]:
        index = 0
        image = self._first
        t0 = time.perf_counter()
        while True:
            yield Frame(index, index / self.fps, image, name=f"{self.path.name}#{index}",
                        decode_ms=(time.perf_counter() - t0) * 1000)
            index += 1
            t0 = time.perf_counter()
            ok, image = self.cap.read()
            if not ok or image is None:
                if self.count and index < self.count - 1:
                    message = f"{self.path}: decoding stopped at frame {index} of {self.count}"
                    self.warnings.append(message)
                    warnings.warn(message, stacklevel=2)
                break

    def close(self) -> None:
        self.cap.release()


def _natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


class ImageFolderSource(FrameSource):
    def __init__(self, path: Path, fps: float | None = None) -> None:
        given = _given_fps(fps)
        # regular files only: cv2.imread on a FIFO named like an image would block forever
        self.files = sorted((p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
                            key=_natural_key)
        if not self.files:
            raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in this folder", path=path)
        self.fps = given if given is not None else DEFAULT_FPS
        self.description = f"{len(self.files)} images in {path} (timed at {self.fps:g} fps)"

    def __len__(self) -> int:
        return len(self.files)

    def __iter__(self) -> Iterator[Frame]:
        for index, file in enumerate(self.files):
            t0 = time.perf_counter()
            image = cv2.imread(str(file), cv2.IMREAD_COLOR)
            ms = (time.perf_counter() - t0) * 1000
            error = "" if image is not None else "could not decode the image (corrupt or truncated)"
            yield Frame(index, index / self.fps, image, name=file.name, error=error, decode_ms=ms)


class CameraSource(FrameSource):
    """A live OpenCV camera: an index, or a ``/dev/videoN`` path; times come from the monotonic clock."""

    live = True

    def __init__(self, index: int | str, fps: float | None = None, max_frames: int | None = None) -> None:
        given = _given_fps(fps)
        if isinstance(index, str):
            self.cap = cv2.VideoCapture(index, cv2.CAP_V4L2)
            if not self.cap.isOpened():
                self.cap = cv2.VideoCapture(index)
        else:
            self.cap = cv2.VideoCapture(index)
        if not self.cap.isOpened():
            raise InputError(f"cannot open camera {index} through OpenCV", hint="check the device index and permissions")
        if given is not None:
            self.cap.set(cv2.CAP_PROP_FPS, given)
        self.fps, warning = _choose_fps(self.cap.get(cv2.CAP_PROP_FPS), given, f"camera {index}")
        if warning:
            self.warnings.append(warning)
        self.max_frames = max_frames
        self.description = f"camera {index} @ {self.fps:g} fps"

    def __iter__(self) -> Iterator[Frame]:
        t_start = time.monotonic()
        clock = _FrameClock(self)
        index = 0
        while self.max_frames is None or index < self.max_frames:
            t0 = time.perf_counter()
            ok, image = self.cap.read()
            if not ok:
                break
            yield Frame(index, clock(time.monotonic() - t_start), image, name=f"camera#{index}",
                        decode_ms=(time.perf_counter() - t0) * 1000)
            index += 1

    def close(self) -> None:
        self.cap.release()


class RealSenseSource(FrameSource):
    """The D435's colour stream through pyrealsense2 (``pip install 'cropline[realsense]'``)."""

    live = True

    def __init__(self, serial: str | None = None, width: int = 640, height: int = 480, fps: int = 30,
                 max_frames: int | None = None) -> None:
        import pyrealsense2 as rs  # optional extra, imported only here

        self.rs = rs
        self.pipeline = rs.pipeline()
        config = rs.config()
        if serial:
            config.enable_device(serial)
        config.enable_stream(rs.stream.color, width, height, rs.format.bgr8, fps)
        try:
            self.pipeline.start(config)
        except RuntimeError as exc:
            raise InputError(f"cannot start the RealSense colour stream: {exc}") from None
        self.fps = float(fps)
        self.max_frames = max_frames
        self.description = f"RealSense {serial or ''} colour {width}x{height} @ {fps} fps"

    def __iter__(self) -> Iterator[Frame]:
        index = 0
        t_first = None
        clock = _FrameClock(self)
        while self.max_frames is None or index < self.max_frames:
            t0 = time.perf_counter()
            frames = self.pipeline.wait_for_frames()
            color = frames.get_color_frame()
            if not color:
                continue
            t_ms = color.get_timestamp()
            t_first = t_ms if t_first is None else t_first
            image = np.asanyarray(color.get_data()).copy()
            yield Frame(index, clock((t_ms - t_first) / 1000.0), image, name=f"realsense#{index}",
                        decode_ms=(time.perf_counter() - t0) * 1000)
            index += 1

    def close(self) -> None:
        self.pipeline.stop()


def read_video_frame(path: str | Path, index: int) -> np.ndarray | None:
    """Frame ``index`` (from 0) of a video file as decoded by OpenCV, or ``None`` when it cannot be read.

    One seek and one read; for calibration views and labelled frames named by their index, not for playback.
    """
    cap = cv2.VideoCapture(str(path))
    try:
        cap.set(cv2.CAP_PROP_POS_FRAMES, int(index))
        ok, image = cap.read()
    finally:
        cap.release()
    return image if ok else None


def open_source(spec: str, *, fps: float | None = None, max_frames: int | None = None) -> FrameSource:
    """Open ``spec``: a video file, an image folder, a camera index (``0``) or device (``/dev/video0``), or
    ``realsense[:SERIAL]``.

    ``realsense`` without pyrealsense2 installed falls back to OpenCV camera 0 with a warning: the D435's colour
    stream is a standard UVC device. A FIFO, socket or other device node is refused (see the module docstring).
    """
    _given_fps(fps)
    if spec.isdigit():
        return CameraSource(int(spec), fps=fps, max_frames=max_frames)
    if spec == "realsense" or spec.startswith("realsense:"):
        serial = spec.split(":", 1)[1] if ":" in spec else None
        try:
            return RealSenseSource(serial, max_frames=max_frames)
        except ImportError:
            warnings.warn("pyrealsense2 is not installed (pip install 'cropline[realsense]'); "
                          "reading the D435 colour stream through OpenCV camera 0 instead", stacklevel=2)
            return CameraSource(0, fps=fps, max_frames=max_frames)
    path = Path(spec)
    if path.is_dir():
        return ImageFolderSource(path, fps=fps)
    if check_openable(path) == "camera":
        return CameraSource(str(path), fps=fps, max_frames=max_frames)
    return VideoFileSource(path, fps=fps)
