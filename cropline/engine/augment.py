"""Training augmentations: mosaic, random affine (scale/translate), HSV, flips, pixel-level copy-paste, motion blur.

Every function is pure given its ``rng`` (a :class:`numpy.random.Generator`): the trainer seeds one generator per
``(seed, epoch, sample)``, so a sample's augmentation does not depend on worker count, rank or where a resumed
run restarted. Boxes are ``xyxy_px`` ``(N, 4)`` float64 in the pixels of the image they come with; class ids
``(N,)`` int64; images BGR ``uint8 (H, W, 3)``.

Defaults are YOLOv5's ``hyp.scratch-low`` values, except ``flipud`` (0.5: seedlings seen from a drone have no up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from cropline.detect.nms import PAD_VALUE

#: A box survives a geometric transform if it keeps at least this many pixels of width and height …
MIN_BOX_PX = 2.0
#: … at least this fraction of its area before the transform, …
MIN_AREA_RATIO = 0.1
#: … and an aspect ratio below this.
MAX_ASPECT_RATIO = 100.0


@dataclass(frozen=True)
class AugmentConfig:
    """Augmentation strengths and probabilities (all 0 turns augmentation off).

    Attributes:
        hsv_h, hsv_s, hsv_v: maximum fractional gains on hue, saturation, value.
        degrees: maximum rotation (±, degrees). translate: maximum shift (±, fraction of the output size).
        scale: zoom range ``1 ± scale``. shear: maximum shear (±, degrees).
        fliplr, flipud: probabilities of a horizontal / vertical flip.
        mosaic: probability that a sample is a 2×2 mosaic of four images.
        copy_paste: probability that a sample receives pasted plants from another image.
        copy_paste_max: at most this many pasted objects per sample.
        copy_paste_exg: excess-green threshold (``(2G − R − B) / 255``) selecting the plant pixels inside a donor
            box; only those pixels are pasted (pixel-level, not the whole box — TIA-YOLOv5's synthesis).
        copy_paste_max_ioa: a paste site is rejected if it covers more than this fraction of an existing box.
        motion_blur: probability that a sample is smeared by a straight motion blur (a cab camera's frames at
            speed, :func:`motion_blur`); 0 by default, so earlier recipes are unchanged.
        motion_blur_max_px: the longest smear, pixels at the training size.
    """

    hsv_h: float = 0.015
    hsv_s: float = 0.7
    hsv_v: float = 0.4
    degrees: float = 0.0
    translate: float = 0.1
    scale: float = 0.5
    shear: float = 0.0
    fliplr: float = 0.5
    flipud: float = 0.5
    mosaic: float = 1.0
    copy_paste: float = 0.5
    copy_paste_max: int = 10
    copy_paste_exg: float = 0.1
    copy_paste_max_ioa: float = 0.3
    motion_blur: float = 0.0
    motion_blur_max_px: int = 12

    @classmethod
    def off(cls) -> AugmentConfig:
        return cls(hsv_h=0, hsv_s=0, hsv_v=0, translate=0, scale=0, fliplr=0, flipud=0, mosaic=0, copy_paste=0,
                   motion_blur=0)


def augment_hsv(image: np.ndarray, rng: np.random.Generator, gain_h: float, gain_s: float,
                gain_v: float) -> np.ndarray:
    """Random gains in HSV space through lookup tables (YOLOv5's method); returns a new image."""
    if not (gain_h or gain_s or gain_v):
        return image
    r = rng.uniform(-1, 1, 3) * (gain_h, gain_s, gain_v) + 1
    hue, sat, val = cv2.split(cv2.cvtColor(image, cv2.COLOR_BGR2HSV))
    x = np.arange(256, dtype=np.float64)
    lut_h = ((x * r[0]) % 180).astype(np.uint8)
    lut_s = np.clip(x * r[1], 0, 255).astype(np.uint8)
    lut_v = np.clip(x * r[2], 0, 255).astype(np.uint8)
    hsv = cv2.merge((cv2.LUT(hue, lut_h), cv2.LUT(sat, lut_s), cv2.LUT(val, lut_v)))
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def motion_blur(image: np.ndarray, rng: np.random.Generator, max_px: int) -> np.ndarray:
    """A straight smear of 3 … ``max_px`` pixels at a random angle, mostly along the image's vertical.

    Why: a camera on a moving tractor smears the ground along the direction of travel, which in a forward view
    runs up the image; real cab video is blurred in most frames while sharp stills are what one labels. Boxes
    are unchanged (the blur keeps the object's centre; its extent grows by at most half the smear).
    """
    length = int(rng.integers(3, max(int(max_px), 3) + 1))
    angle = np.deg2rad(90.0 + rng.uniform(-35.0, 35.0))
    kernel = np.zeros((length, length), np.float32)
    c = (length - 1) / 2.0
    dx, dy = math.cos(angle) * c, math.sin(angle) * c
    cv2.line(kernel, (round(c - dx), round(c - dy)), (round(c + dx), round(c + dy)), 1.0, 1, cv2.LINE_AA)
    kernel /= kernel.sum()
    return cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REFLECT)


def flip_lr(image: np.ndarray, xyxy_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = image.shape[1]
    return np.ascontiguousarray(image[:, ::-1]), np.column_stack((w - xyxy_px[:, 2], xyxy_px[:, 1],
                                                                  w - xyxy_px[:, 0], xyxy_px[:, 3]))


def flip_ud(image: np.ndarray, xyxy_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h = image.shape[0]
    return np.ascontiguousarray(image[::-1]), np.column_stack((xyxy_px[:, 0], h - xyxy_px[:, 3],
                                                               xyxy_px[:, 2], h - xyxy_px[:, 1]))


def _box_candidates(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    w0, h0 = before[:, 2] - before[:, 0], before[:, 3] - before[:, 1]
    w1, h1 = after[:, 2] - after[:, 0], after[:, 3] - after[:, 1]
    aspect = np.maximum(w1 / (h1 + 1e-16), h1 / (w1 + 1e-16))
    return (w1 > MIN_BOX_PX) & (h1 > MIN_BOX_PX) & (w1 * h1 / (w0 * h0 + 1e-16) > MIN_AREA_RATIO) & (
        aspect < MAX_ASPECT_RATIO)


def random_affine(image: np.ndarray, xyxy_px: np.ndarray, class_id: np.ndarray, rng: np.random.Generator, *,
                  out_hw: tuple[int, int], degrees: float = 0.0, translate: float = 0.1, scale: float = 0.5,
                  shear: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotate/scale/shear about the input's centre, then place it at the output's centre shifted by ``translate``.

    The output is ``out_hw``; a mosaic canvas (twice the size) is cropped to its centre this way. Boxes are
    the axis-aligned hulls of their transformed corners, clipped; boxes that shrink away are dropped.
    """
    h_in, w_in = image.shape[:2]
    h_out, w_out = out_hw
    centre = np.eye(3)
    centre[0, 2], centre[1, 2] = -w_in / 2, -h_in / 2
    rot = np.eye(3)
    angle, zoom = rng.uniform(-degrees, degrees), rng.uniform(1 - scale, 1 + scale)
    rot[:2] = cv2.getRotationMatrix2D(angle=angle, center=(0, 0), scale=zoom)
    sh = np.eye(3)
    sh[0, 1] = math.tan(math.radians(rng.uniform(-shear, shear)))
    sh[1, 0] = math.tan(math.radians(rng.uniform(-shear, shear)))
    move = np.eye(3)
    move[0, 2] = rng.uniform(0.5 - translate, 0.5 + translate) * w_out
    move[1, 2] = rng.uniform(0.5 - translate, 0.5 + translate) * h_out
    m = move @ sh @ rot @ centre
    out = cv2.warpAffine(image, m[:2], dsize=(w_out, h_out), borderValue=(PAD_VALUE,) * 3)
    if len(xyxy_px) == 0:
        return out, xyxy_px.reshape(0, 4), class_id
    corners = np.ones((len(xyxy_px) * 4, 3))
    corners[:, :2] = xyxy_px[:, [0, 1, 2, 3, 0, 3, 2, 1]].reshape(-1, 2)
    corners = (corners @ m.T)[:, :2].reshape(-1, 8)
    xs, ys = corners[:, [0, 2, 4, 6]], corners[:, [1, 3, 5, 7]]
    boxes = np.column_stack((xs.min(1), ys.min(1), xs.max(1), ys.max(1)))
    boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, w_out)
    boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, h_out)
    keep = _box_candidates(xyxy_px * zoom, boxes)
    return out, boxes[keep], class_id[keep]


def mosaic4(images: list[np.ndarray], boxes: list[np.ndarray], classes: list[np.ndarray], size: int,
            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tile four images around a random centre of a ``2·size`` square canvas (YOLOv5's mosaic).

    Each image (already resized so that its long side is ``size``) fills one quadrant towards the centre point,
    cropped where it does not fit. Returns the ``(2·size, 2·size, 3)`` canvas and its boxes; crop it back to
    ``size`` with :func:`random_affine` (``out_hw=(size, size)``).
    """
    s = size
    xc, yc = (int(rng.uniform(s / 2, 3 * s / 2)) for _ in range(2))
    canvas = np.full((2 * s, 2 * s, 3), PAD_VALUE, dtype=np.uint8)
    all_boxes, all_cls = [], []
    for i, (img, b, c) in enumerate(zip(images, boxes, classes, strict=True)):
        h, w = img.shape[:2]
        if i == 0:  # top left
            x1a, y1a, x2a, y2a = max(xc - w, 0), max(yc - h, 0), xc, yc
            x1b, y1b, x2b, y2b = w - (x2a - x1a), h - (y2a - y1a), w, h
        elif i == 1:  # top right
            x1a, y1a, x2a, y2a = xc, max(yc - h, 0), min(xc + w, 2 * s), yc
            x1b, y1b, x2b, y2b = 0, h - (y2a - y1a), min(w, x2a - x1a), h
        elif i == 2:  # bottom left
            x1a, y1a, x2a, y2a = max(xc - w, 0), yc, xc, min(2 * s, yc + h)
            x1b, y1b, x2b, y2b = w - (x2a - x1a), 0, w, min(y2a - y1a, h)
        else:  # bottom right
            x1a, y1a, x2a, y2a = xc, yc, min(xc + w, 2 * s), min(2 * s, yc + h)
            x1b, y1b, x2b, y2b = 0, 0, min(w, x2a - x1a), min(y2a - y1a, h)
        canvas[y1a:y2a, x1a:x2a] = img[y1b:y2b, x1b:x2b]
        shifted = b + np.array([x1a - x1b, y1a - y1b, x1a - x1b, y1a - y1b], dtype=np.float64)
        all_boxes.append(shifted)
        all_cls.append(c)
    xyxy = np.concatenate(all_boxes).reshape(-1, 4)
    cls = np.concatenate(all_cls).astype(np.int64)
    clipped = xyxy.clip(0, 2 * s)
    keep = _box_candidates(xyxy, clipped)
    return canvas, clipped[keep], cls[keep]


def excess_green_mask(patch_bgr: np.ndarray, threshold: float) -> np.ndarray:
    """Plant pixels of a BGR patch: ``(2G − R − B) / 255 > threshold`` → bool ``(h, w)``."""
    b, g, r = (patch_bgr[..., i].astype(np.float32) for i in range(3))
    return (2 * g - r - b) / 255.0 > threshold


def copy_paste(image: np.ndarray, xyxy_px: np.ndarray, class_id: np.ndarray, donor: np.ndarray,
               donor_xyxy_px: np.ndarray, donor_class_id: np.ndarray, rng: np.random.Generator, *,
               max_objects: int = 10, exg_threshold: float = 0.1,
               max_ioa: float = 0.3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Paste the plant pixels of up to ``max_objects`` donor boxes at random free places of ``image``.

    TIA-YOLOv5's "pixel-level synthesis" pastes object pixels, not rectangles; with box labels only, the object
    pixels are those inside the box that pass the excess-green test (:func:`excess_green_mask`), which separates
    seedlings from soil and straw. Each pasted object adds its box (the hull of the pasted pixels) and class. A
    site is skipped if it would cover more than ``max_ioa`` of an existing or already pasted box.
    """
    out = image.copy()
    boxes, classes = [xyxy_px.reshape(-1, 4)], [class_id.reshape(-1)]
    h, w = image.shape[:2]
    order = rng.permutation(len(donor_xyxy_px))[:max_objects]
    for j in order:
        x1, y1, x2, y2 = np.round(donor_xyxy_px[j]).astype(int)
        x1, y1 = max(x1, 0), max(y1, 0)
        x2, y2 = min(x2, donor.shape[1]), min(y2, donor.shape[0])
        pw, ph = x2 - x1, y2 - y1
        if pw < MIN_BOX_PX or ph < MIN_BOX_PX or pw >= w or ph >= h:
            continue
        patch = donor[y1:y2, x1:x2]
        mask = excess_green_mask(patch, exg_threshold)
        if not mask.any():
            continue
        ys, xs = np.nonzero(mask)
        u0, v0 = int(rng.integers(0, w - pw + 1)), int(rng.integers(0, h - ph + 1))
        new_box = np.array([[u0 + xs.min(), v0 + ys.min(), u0 + xs.max() + 1, v0 + ys.max() + 1]], dtype=np.float64)
        existing = np.concatenate(boxes)
        if len(existing):
            area = np.prod(existing[:, 2:] - existing[:, :2], axis=1)
            lt = np.maximum(new_box[:, :2], existing[:, :2])
            rb = np.minimum(new_box[:, 2:], existing[:, 2:])
            inter = np.prod(np.clip(rb - lt, 0, None), axis=1)
            if np.any(inter / np.maximum(area, 1e-9) > max_ioa):
                continue
        region = out[v0:v0 + ph, u0:u0 + pw]
        region[mask] = patch[mask]
        boxes.append(new_box)
        classes.append(donor_class_id[j:j + 1])
    return out, np.concatenate(boxes).reshape(-1, 4), np.concatenate(classes).astype(np.int64)
