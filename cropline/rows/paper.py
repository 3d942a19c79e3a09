"""The paper's image-space offset (its Eq. 7–10), reproduced exactly, for comparison.

Liu et al. (2025) fit ``y = m·x + c`` by least squares to the box centres of the middle row (Eq. 7), intersect the
line with the image's horizontal centre line ``y = y0`` (Eq. 8: ``x1 = (y0 − c)/m``), take ``P = x1 − x0`` px
(Eq. 9) and convert with the image's spatial resolution ``R`` (px/mm): ``d = P / R`` (Eq. 10).

What this leaves out, and why the ground-plane fit is the default: the row is measured where it crosses the
image centre (about 4.3 m ahead for the paper's mount), not at the implement; heading and perspective are ignored;
``y = m·x + c`` is ill-conditioned for the near-vertical rows a well-aligned tractor sees; and ``R`` varies across
the image. Which points belong to the middle row is not said in the paper; here the caller passes them (the
pipeline uses the ground-plane assignment, so both methods see the same points).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PaperOffset:
    """Eq. 7–10 outputs: line ``y = m·x + c`` (px), intersection ``x1`` (px), ``P`` (px) and ``d`` (mm)."""

    m: float
    c: float
    x1_px: float
    offset_px: float
    offset_mm: float


def paper_offset(uv_px: np.ndarray, image_centre_uv_px: tuple[float, float], resolution_px_per_mm: float) -> PaperOffset | None:
    """The paper's offset from the middle row's box centres ``(N, 2)``; ``None`` with fewer than 2 points.

    Sign: the paper's ``P = x1 − x0`` is positive when the row crosses the centre line right of the image centre,
    i.e. the row is right of the camera → the implement is *left* of the row. To report in the project's
    convention (positive = implement right of the row) the returned ``offset_mm`` is ``−P/R``; ``offset_px`` keeps
    the paper's own sign.
    """
    uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
    if len(uv) < 2:
        return None
    x, y = uv[:, 0], uv[:, 1]
    n = len(x)
    denom = n * (x * x).sum() - x.sum() ** 2
    if abs(denom) < 1e-12:
        return None  # a perfectly vertical row: Eq. 7 has no finite slope
    m = (n * (x * y).sum() - x.sum() * y.sum()) / denom  # Eq. 7
    c = (y.sum() - m * x.sum()) / n
    if abs(m) < 1e-12:
        return None
    x0, y0 = image_centre_uv_px
    x1 = (y0 - c) / m  # Eq. 8
    p = x1 - x0  # Eq. 9
    return PaperOffset(float(m), float(c), float(x1), float(p), float(-p / resolution_px_per_mm))  # Eq. 10
