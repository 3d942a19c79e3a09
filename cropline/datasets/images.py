"""Finding, reading and writing dataset images, with EXIF orientation honoured and damage detected.

Drone and phone JPEGs often carry an EXIF ``Orientation`` tag instead of rotated pixels. Labels drawn in
LabelImg-like tools, and YOLO trainers, refer to the image *as displayed*, so every reader here applies the tag
first; the size reported for an image is the displayed size. Truncated files are common after interrupted
copies from a drone's SD card and decode to grey bands without complaint in OpenCV, so images are decoded with
Pillow, which raises on a truncated stream.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from cropline.errors import InputError
from cropline.fileio import atomic_path

#: Suffixes (lower case) that are treated as images when a folder is scanned.
IMAGE_SUFFIXES: tuple[str, ...] = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")

#: EXIF ``Orientation`` values that swap width and height (rotations by 90°, with or without a mirror).
_ORIENTATIONS_SWAPPING_AXES = (5, 6, 7, 8)
_EXIF_ORIENTATION_TAG = 274

#: JPEG quality for tiles and synthetic images: high enough that re-encoding does not visibly soften seedlings.
JPEG_QUALITY = 95


def is_image(path: Path) -> bool:
    return path.suffix.lower() in IMAGE_SUFFIXES and not path.name.startswith(".")


def list_images(folder: str | Path, *, recursive: bool = True) -> list[Path]:
    """Image files under ``folder``, sorted by path so that every run sees them in the same order."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("is not a folder", path=folder)
    found: Iterable[Path] = folder.rglob("*") if recursive else folder.iterdir()
    return sorted(p for p in found if p.is_file() and is_image(p))


def image_size_wh(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` in pixels as displayed (EXIF orientation applied), read from the header only."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            width, height = im.size
            orientation = im.getexif().get(_EXIF_ORIENTATION_TAG, 1)
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError) as exc:
        raise InputError(f"cannot read image header: {exc}", path=path) from None
    if orientation in _ORIENTATIONS_SWAPPING_AXES:
        return height, width
    return width, height


def read_image_bgr(path: str | Path) -> np.ndarray:
    """Decode an image fully, apply its EXIF orientation and return it as BGR.

    Returns:
        shape ``(H, W, 3)`` uint8, BGR (OpenCV's channel order), as displayed.

    Raises:
        InputError: the file is missing, not an image, or truncated/corrupt (the message says which).
    """
    from PIL import Image, ImageOps, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.load()  # raises OSError("image file is truncated ...") on a cut-off JPEG/PNG
            im = ImageOps.exif_transpose(im)
            rgb = np.asarray(im.convert("RGB"))
    except FileNotFoundError:
        raise InputError("image not found", path=path) from None
    except UnidentifiedImageError:
        raise InputError("not a readable image (unknown or corrupt format)", path=path) from None
    except (OSError, SyntaxError, ValueError) as exc:
        kind = "truncated" if "truncated" in str(exc).lower() else "corrupt"
        raise InputError(f"{kind} image: {exc}", path=path) from None
    return np.ascontiguousarray(rgb[:, :, ::-1])


def write_image(path: str | Path, image_bgr: np.ndarray, *, atomic: bool = True) -> None:
    """Write a BGR uint8 image; the format follows the suffix (JPEG at :data:`JPEG_QUALITY`).

    Atomic by default; ``atomic=False`` writes in place, for images inside a folder that is itself built
    atomically (:func:`cropline.fileio.atomic_dir`).
    """
    path = Path(path)
    params: list[int] = []
    if path.suffix.lower() in (".jpg", ".jpeg"):
        params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
    if not atomic:
        path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(path), image_bgr, params):
            raise InputError("could not write image", path=path)
        return
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), image_bgr, params):
            raise InputError("could not write image", path=path)
