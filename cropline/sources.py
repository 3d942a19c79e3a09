"""Frame sources: a video file, a folder of images, an OpenCV camera, or a RealSense D435.

Every source yields :class:`Frame` objects with a capture time in seconds. A frame that cannot be decoded comes
through with ``image_bgr = None`` and an ``error`` so the pipeline can mark it and go on; a source that cannot be
opened at all raises :class:`~cropline.errors.InputError` at once.
"""

from __future__ import annotations

import re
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
    """Base class: iterate to get frames; ``len()`` is the frame count when known (else 0)."""

    fps: float = DEFAULT_FPS
    description: str = ""

    def __iter__(self) -> Iterator[Frame]:
        raise NotImplementedError

    def __len__(self) -> int:
        return 0

    def close(self) -> None:
        """Release the device or file."""


class VideoFileSource(FrameSource):
    def __init__(self, path: Path, fps: float | None = None) -> None:
        self.path = path
        self.cap = cv2.VideoCapture(str(path))
        if not self.cap.isOpened():
            raise InputError("cannot open this video (missing, not a video, or a codec OpenCV's FFMPEG lacks)",
                             path=path, hint="try converting it: ffmpeg -i IN -c:v mjpeg OUT.avi")
        ok, first = self.cap.read()
        if not ok or first is None:
            self.cap.release()
            raise InputError("the video opened but no frame could be decoded", path=path)
        self._first = first
        native = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps or (native if native and native > 0 else DEFAULT_FPS))
        self.count = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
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
                    warnings.warn(f"{self.path}: decoding stopped at frame {index} of {self.count}", stacklevel=2)
                break

    def close(self) -> None:
        self.cap.release()


def _natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


class ImageFolderSource(FrameSource):
    def __init__(self, path: Path, fps: float | None = None) -> None:
        self.files = sorted((p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=_natural_key)
        if not self.files:
            raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in this folder", path=path)
        self.fps = float(fps or DEFAULT_FPS)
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
    """A live OpenCV camera; times come from the monotonic clock."""

    def __init__(self, index: int, fps: float | None = None, max_frames: int | None = None) -> None:
        self.cap = cv2.VideoCapture(index)
        if not self.cap.isOpened():
            raise InputError(f"cannot open camera {index} through OpenCV", hint="check the device index and permissions")
        if fps:
            self.cap.set(cv2.CAP_PROP_FPS, fps)
        self.fps = float(self.cap.get(cv2.CAP_PROP_FPS) or fps or DEFAULT_FPS)
        self.max_frames = max_frames
        self.description = f"camera {index} @ {self.fps:g} fps"

    def __iter__(self) -> Iterator[Frame]:
        t_start = time.monotonic()
        index = 0
        while self.max_frames is None or index < self.max_frames:
            t0 = time.perf_counter()
            ok, image = self.cap.read()
            if not ok:
                break
            yield Frame(index, time.monotonic() - t_start, image, name=f"camera#{index}",
                        decode_ms=(time.perf_counter() - t0) * 1000)
            index += 1

    def close(self) -> None:
        self.cap.release()


class RealSenseSource(FrameSource):
    """The D435's colour stream through pyrealsense2 (``pip install 'cropline[realsense]'``)."""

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
        while self.max_frames is None or index < self.max_frames:
            t0 = time.perf_counter()
            frames = self.pipeline.wait_for_frames()
            color = frames.get_color_frame()
            if not color:
                continue
            t_ms = color.get_timestamp()
            t_first = t_ms if t_first is None else t_first
            image = np.asanyarray(color.get_data()).copy()
            yield Frame(index, (t_ms - t_first) / 1000.0, image, name=f"realsense#{index}",
                        decode_ms=(time.perf_counter() - t0) * 1000)
            index += 1

    def close(self) -> None:
        self.pipeline.stop()


def open_source(spec: str, *, fps: float | None = None, max_frames: int | None = None) -> FrameSource:
    """Open ``spec``: a video file, an image folder, a camera index (``0``), or ``realsense[:SERIAL]``.

    ``realsense`` without pyrealsense2 installed falls back to OpenCV camera 0 with a warning: the D435's colour
    stream is a standard UVC device.
    """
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
    if not path.exists():
        raise InputError("no such video file, image folder or camera", path=path)
    return VideoFileSource(path, fps=fps)
