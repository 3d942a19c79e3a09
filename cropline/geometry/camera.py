"""Pixel ↔ ground-plane mapping through a calibrated, mounted camera.

The ground is the tractor frame's ``Z = 0`` plane (flat-field assumption, as in the paper). Pixels are undistorted
first, turned into rays, rotated into the tractor frame and intersected with the ground. Rays at or above the
horizon have no ground point and come back as NaN, never as a silently wrong number.

Pixel convention: ``uv_px`` in this project puts the origin at the top-left *corner* of the image (pixel
``(i, j)`` covers ``[j, j+1) × [i, i+1)``, its centre at ``(j + 0.5, i + 0.5)``): box edges from connected
components, YOLO's normalised labels and the image border ``[0, W] × [0, H]`` all live there. OpenCV's camera
matrix puts pixel *centres* at integers. :class:`CameraModel` converts, in one place (:data:`PIXEL_CENTRE_OFFSET`):
``ground_to_pixel`` = ``cv2.projectPoints`` + 0.5. Forgetting this half pixel is a systematic error of several
millimetres on the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.geometry.mount import CameraMount

# A ray must descend at least this steeply (dz per unit length) to count as hitting the ground; shallower rays
# meet the ground so far away (> ~height / 1e-9) that the point carries no information.
_MIN_RAY_DESCENT = 1e-9
#: project pixel coordinates (corner origin) − OpenCV pixel coordinates (centre origin)
PIXEL_CENTRE_OFFSET = 0.5


@dataclass(frozen=True)
class CameraModel:
    """A calibrated camera at a known mount: the whole image → ground geometry."""

    intrinsics: CameraIntrinsics
    mount: CameraMount

    @property
    def rvec_tvec_camera_from_tractor(self) -> tuple[np.ndarray, np.ndarray]:
        """Rodrigues vector and translation (mm) of ``camera_from_tractor``, as ``cv2.projectPoints`` takes them."""
        t = self.mount.camera_from_tractor
        rvec, _ = cv2.Rodrigues(t[:3, :3])
        return rvec.reshape(3), t[:3, 3].copy()

    def rays_tractor(self, uv_px: np.ndarray) -> np.ndarray:
        """Unit viewing rays ``(N, 3)`` in the tractor frame for pixels ``(N, 2)``."""
        xy = self.intrinsics.undistort_to_normalized(np.asarray(uv_px, dtype=np.float64) - PIXEL_CENTRE_OFFSET)
        r = self.mount.rotation_tractor_from_camera
        # per-coordinate arithmetic, not ``@``: a small (N,3)@(3,3) product goes through multithreaded BLAS,
        # which on a busy 2-core machine costs 100× more than these few vector operations
        x, y = xy[:, 0], xy[:, 1]
        rays = np.column_stack([r[i, 0] * x + r[i, 1] * y + r[i, 2] for i in range(3)])
        return rays / np.sqrt((rays * rays).sum(axis=1, keepdims=True))

    def pixel_to_ground(self, uv_px: np.ndarray) -> np.ndarray:
        """Image pixels ``(N, 2)`` → ground points ``xy_tractor_mm`` ``(N, 2)``; NaN where the ray misses the ground."""
        return self.pixel_to_plane(uv_px, 0.0)

    def pixel_to_plane(self, uv_px: np.ndarray, z_mm: float) -> np.ndarray:
        """Pixels ``(N, 2)`` → ``(X, Y)`` (mm) where their rays meet the horizontal plane ``Z = z_mm``.

        ``z_mm = 0`` is the ground; a positive height is, e.g., the middle of a seedling's leaves. NaN where the
        ray does not descend to the plane (at or above the horizon, or a plane above the camera).
        """
        uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
        rays = self.rays_tractor(uv)
        centre = self.mount.position_tractor_mm
        out = np.full((len(uv), 2), np.nan)
        drop = centre[2] - z_mm
        if drop <= 0:
            return out
        hits = rays[:, 2] < -_MIN_RAY_DESCENT
        s = -drop / rays[hits, 2]
        out[hits] = centre[:2] + s[:, None] * rays[hits, :2]
        return out

    def ground_to_pixel(self, xy_tractor_mm: np.ndarray) -> np.ndarray:
        """Ground points ``(N, 2)`` (``Z = 0``) → pixels ``(N, 2)``; NaN for points behind the camera."""
        xy = np.asarray(xy_tractor_mm, dtype=np.float64).reshape(-1, 2)
        return self.tractor_to_pixel(np.column_stack((xy, np.zeros(len(xy)))))

    def tractor_to_pixel(self, xyz_tractor_mm: np.ndarray) -> np.ndarray:
        """Tractor-frame points ``(N, 3)`` → pixels ``(N, 2)``; NaN for points at or behind the image plane, and
        for points so far outside the view that the lens model would fold them back in
        (:meth:`CameraIntrinsics.projectable_radius`)."""
        xyz = np.asarray(xyz_tractor_mm, dtype=np.float64).reshape(-1, 3)
        t = self.mount.camera_from_tractor
        r, c = t[:3, :3], t[:3, 3]
        cam = np.column_stack([r[i, 0] * xyz[:, 0] + r[i, 1] * xyz[:, 1] + r[i, 2] * xyz[:, 2] + c[i]
                               for i in range(3)])  # not ``@``: see rays_tractor
        out = np.full((len(xyz), 2), np.nan)
        front = cam[:, 2] > 1e-9
        xy = cam[front, :2] / cam[front, 2:3]
        # beyond the lens model's one-to-one radius a point would fold back into the image: not projectable
        xy[(xy * xy).sum(axis=1) > self.intrinsics.projectable_radius() ** 2] = np.nan
        out[front] = self.intrinsics.distort_normalized(xy) + PIXEL_CENTRE_OFFSET
        return out

    def horizon_v_px(self, u_px: float | None = None) -> float:
        """Image row of the horizon at column ``u_px`` (the centre column by default), ignoring distortion.

        Rows with ``v`` greater than this see the ground. May lie outside the image.
        """
        u = self.intrinsics.cx if u_px is None else float(u_px) - PIXEL_CENTRE_OFFSET
        k = self.intrinsics.camera_matrix
        r = self.mount.rotation_tractor_from_camera
        # ray_tractor_z = r[2] . K^-1 [u, v, 1] = 0  → solve for v
        kinv = np.linalg.inv(k)
        a = r[2] @ kinv  # coefficients of (u, v, 1)
        if abs(a[1]) < 1e-15:
            return float("nan")
        return float(-(a[0] * u + a[2]) / a[1]) + PIXEL_CENTRE_OFFSET

    def sees_ground(self) -> bool:
        """True when some of the image's bottom row looks down onto the ground."""
        w, h = self.intrinsics.size
        bottom = np.column_stack((np.linspace(0, w, 9), np.full(9, float(h))))
        return bool(np.any(np.isfinite(self.pixel_to_ground(bottom)[:, 0])))

    def ground_resolution_mm_per_px(self, uv_px: np.ndarray) -> np.ndarray:
        """Ground distance covered by one pixel step in ``u`` and in ``v`` at each pixel, shape ``(N, 2)`` (mm/px)."""
        uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
        g = self.pixel_to_ground(uv)
        gu = self.pixel_to_ground(uv + [0.5, 0.0]) - self.pixel_to_ground(uv - [0.5, 0.0])
        gv = self.pixel_to_ground(uv + [0.0, 0.5]) - self.pixel_to_ground(uv - [0.0, 0.5])
        res = np.column_stack((np.linalg.norm(gu, axis=1), np.linalg.norm(gv, axis=1)))
        res[~np.isfinite(g[:, 0])] = np.nan
        return res
