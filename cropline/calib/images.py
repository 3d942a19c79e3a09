"""Where calibration views come from: image files, folders of them, or frames sampled from a video.

Views are yielded lazily (a long video is never held in memory) as grey images with a name that points back to the
file, and frame, a user can open — every later message about a view uses that name.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from cropline.errors import InputError

IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp"})
VIDEO_SUFFIXES = frozenset({".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg"})
# Every Nth frame of a video: at 30 fps a hand-held board moves little in a third of a second, and the
# duplicate filter removes what is still too close.
DEFAULT_VIDEO_EVERY = 10


@dataclass(frozen=True)
class GreyImage:
    """One candidate view: ``image`` shape ``(H, W)`` uint8, named ``path`` or ``path#frameNNNNN``."""

    name: str
    image: np.ndarray

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return (int(self.image.shape[1]), int(self.image.shape[0]))


def expand_inputs(inputs: Sequence[str | Path]) -> list[Path]:
    """Files and folders → a sorted list of image and video files (folders are not searched recursively)."""
    files: list[Path] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise InputError("folder holds no images (.jpg, .png, .bmp, .tif, …)", path=path)
            files.extend(found)
        elif path.is_file():
            if path.suffix.lower() not in IMAGE_SUFFIXES | VIDEO_SUFFIXES:
                raise InputError(f"not an image or video file (suffix {path.suffix or 'none'!r})", path=path)
            files.append(path)
        else:
            raise InputError("no such file or folder", path=path)
    if not files:
        raise InputError("no input images given", hint="pass image files, a folder of images or a video")
    return files


def count_frames(files: Sequence[Path], *, video_every: int = DEFAULT_VIDEO_EVERY) -> int:
    """How many views :func:`iter_grey_images` will yield (for a progress bar); video counts are estimates."""
    total = 0
    for path in files:
        if path.suffix.lower() in VIDEO_SUFFIXES:
            cap = cv2.VideoCapture(str(path))
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
            cap.release()
            total += max(1, -(-n // video_every))
        else:
            total += 1
    return total


def read_grey(path: str | Path) -> np.ndarray:
    """One image file as grey uint8 ``(H, W)``; :class:`InputError` naming the file when it cannot be decoded."""
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise InputError("could not be read as an image", path=path)
    return image


def iter_grey_images(files: Sequence[Path], *, video_every: int = DEFAULT_VIDEO_EVERY) -> Iterator[GreyImage]:
    """Yield every image file and every ``video_every``-th frame of each video, in grey."""
    if video_every < 1:
        raise InputError(f"must be at least 1, got {video_every}", field="--every")
    for path in files:
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            yield GreyImage(str(path), read_grey(path))
            continue
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise InputError("could not be opened as a video", path=path)
        try:
            index = 0
            while True:
                ok = cap.grab()
                if not ok:
                    break
                if index % video_every == 0:
                    ok, frame = cap.retrieve()
                    if ok:
                        grey = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                        yield GreyImage(f"{path}#frame{index:05d}", grey)
                index += 1
            if index == 0:
                raise InputError("video has no readable frames", path=path)
        finally:
            cap.release()


def load_view_grey(name: str) -> np.ndarray:
    """The grey image behind a view name from :func:`iter_grey_images` (``path`` or ``path#frameNNNNN``)."""
    if "#frame" not in name:
        return read_grey(name)
    from cropline.sources import read_video_frame

    path, frame = name.rsplit("#frame", 1)
    image = read_video_frame(path, int(frame))
    if image is None:
        raise InputError(f"frame {int(frame)} could not be read", path=path)
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
