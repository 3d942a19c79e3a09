"""Plant points: detections → one point per plant, in the image and on the ground (tractor frame).

The paper takes the box centre (its Eq. 5–6). In a pitched forward view a seedling's box centre lies *above* the
point where the plant meets the soil, so projecting it onto the ground puts the plant too far ahead (and, off the
centre column, too far out); ``anchor="bottom"`` uses the box's bottom-centre, the ground-contact point of an
upright plant. For a top-down (drone) view both coincide.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from cropline.detect.base import Detections
from cropline.geometry.camera import CameraModel

Anchor = Literal["center", "bottom"]


@dataclass(frozen=True)
class PlantPoints:
    """One point per detected plant.

    Attributes:
        uv_px: shape ``(N, 2)``, image pixels of the chosen anchor.
        xy_tractor_mm: shape ``(N, 2)``, the anchor on the ground in the tractor frame; NaN-free (points whose ray
            misses the ground are dropped).
        weight: shape ``(N,)``, detection confidence in ``[0, 1]``, used to weight fits.
        det_index: shape ``(N,)``, index of the detection each point came from.
    """

    uv_px: np.ndarray
    xy_tractor_mm: np.ndarray
    weight: np.ndarray
    det_index: np.ndarray

    def __len__(self) -> int:
        return len(self.uv_px)

    def subset(self, mask: np.ndarray) -> PlantPoints:
        return PlantPoints(self.uv_px[mask], self.xy_tractor_mm[mask], self.weight[mask], self.det_index[mask])


def anchor_points_uv(detections: Detections, anchor: Anchor) -> np.ndarray:
    if anchor == "center":
        return detections.centers_uv_px
    if anchor == "bottom":
        return detections.bottom_centers_uv_px
    raise ValueError(f"anchor must be 'center' or 'bottom', got {anchor!r}")


def plant_points(detections: Detections, model: CameraModel, *, anchor: Anchor = "bottom",
                 max_range_mm: float = 12_000.0) -> PlantPoints:
    """Project detections onto the ground, dropping points beyond ``max_range_mm`` ahead of the camera.

    Far points carry little lateral information (a pixel covers decimetres there) but can dominate a fit.
    """
    uv = anchor_points_uv(detections, anchor)
    xy = model.pixel_to_ground(uv) if len(uv) else np.zeros((0, 2))
    ok = np.isfinite(xy[:, 0]) & ((xy[:, 1] - model.mount.forward_mm) <= max_range_mm)
    idx = np.flatnonzero(ok)
    return PlantPoints(uv[ok], xy[ok], detections.confidence[ok], idx)
