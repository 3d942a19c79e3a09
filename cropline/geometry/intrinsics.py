"""Pinhole intrinsics with OpenCV's distortion model, and the pixel ↔ normalised-ray maps.

Distortion follows OpenCV exactly (``k1, k2, p1, p2[, k3[, k4, k5, k6]]``), so that files written by
``cv2.calibrateCamera``, MATLAB's toolbox (after conversion) or ROS ``camera_info`` mean the same thing here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)


def undistort_points_iter(uv_px: np.ndarray, camera_matrix: np.ndarray, dist_coeffs: np.ndarray,
                          criteria: tuple[int, int, float]) -> np.ndarray:
    """``cv2.undistortPoints`` iterated to ``criteria`` (normalised coordinates out), on OpenCV 4.x and 5.x.

    OpenCV 4.x has the criteria only in ``cv2.undistortPointsIter`` (its ``undistortPoints`` runs a fixed 5
    iterations); OpenCV 5.x dropped ``undistortPointsIter`` and gave ``undistortPoints`` a ``criteria`` argument.
    Both give the same result (checked to 1e-15 on 4.14 and 5.1). ``uv_px``: ``(N, 1, 2)`` float64.
    """
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x
        return cv2.undistortPointsIter(uv_px, camera_matrix, dist_coeffs, None, None, criteria)
    return cv2.undistortPoints(uv_px, camera_matrix, dist_coeffs, criteria=criteria)  # OpenCV 5.x


_RADIUS_CACHE: dict[tuple, float] = {}


@dataclass(frozen=True)
class CameraIntrinsics:
    """Camera matrix, distortion and image size.

    Attributes:
        camera_matrix: shape ``(3, 3)`` float64, ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
        dist_coeffs: shape ``(n,)`` float64, OpenCV order, ``n`` in {0, 4, 5, 8}.
        width_px, height_px: the image size the matrix belongs to.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    width_px: int
    height_px: int

    def __post_init__(self) -> None:
        k = np.asarray(self.camera_matrix, dtype=np.float64)
        d = np.asarray(self.dist_coeffs, dtype=np.float64).reshape(-1)
        if k.shape != (3, 3):
            raise ValueError(f"camera_matrix must be 3x3, got shape {k.shape}")
        if d.size not in (0, 4, 5, 8, 12, 14):
            raise ValueError(f"dist_coeffs must have 0, 4, 5, 8, 12 or 14 terms, got {d.size}")
        if not (k[0, 0] > 0 and k[1, 1] > 0):
            raise ValueError(f"focal lengths must be positive, got fx={k[0, 0]}, fy={k[1, 1]}")
        if int(self.width_px) <= 0 or int(self.height_px) <= 0:
            raise ValueError(f"image size must be positive, got {self.width_px}x{self.height_px}")
        k.setflags(write=False)
        d.setflags(write=False)
        object.__setattr__(self, "camera_matrix", k)
        object.__setattr__(self, "dist_coeffs", d)
        object.__setattr__(self, "width_px", int(self.width_px))
        object.__setattr__(self, "height_px", int(self.height_px))

    @classmethod
    def from_pinhole(cls, fx: float, fy: float, cx: float, cy: float, width_px: int, height_px: int,
                     dist_coeffs: np.ndarray | tuple[float, ...] = ()) -> CameraIntrinsics:
        k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(k, np.asarray(dist_coeffs, dtype=np.float64), width_px, height_px)

    @property
    def _no_distortion(self) -> bool:
        """All distortion coefficients zero (but present) and no skew: OpenCV's undistortion is a scaling."""
        return bool(self.dist_coeffs.size and self.camera_matrix[0, 1] == 0.0 and not self.dist_coeffs.any())

    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])

    @property
    def fy(self) -> float:
        return float(self.camera_matrix[1, 1])

    @property
    def cx(self) -> float:
        return float(self.camera_matrix[0, 2])

    @property
    def cy(self) -> float:
        return float(self.camera_matrix[1, 2])

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return (self.width_px, self.height_px)

    @property
    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view of the pinhole (distortion ignored), degrees."""
        h = np.degrees(np.arctan(self.cx / self.fx) + np.arctan((self.width_px - self.cx) / self.fx))
        v = np.degrees(np.arctan(self.cy / self.fy) + np.arctan((self.height_px - self.cy) / self.fy))
        return float(h), float(v)

    def scaled(self, width_px: int, height_px: int) -> CameraIntrinsics:
        """The same camera at another resolution (a resized stream): K scales, distortion does not."""
        sx, sy = width_px / self.width_px, height_px / self.height_px
        k = self.camera_matrix.copy()
        k[0, :] *= sx
        k[1, :] *= sy
        return CameraIntrinsics(k, self.dist_coeffs, width_px, height_px)

    def undistort_to_normalized(self, uv_px: np.ndarray) -> np.ndarray:
        """Pixels ``(N, 2)`` → undistorted normalised image coordinates ``(N, 2)`` (``x/z, y/z`` in the camera frame)."""
        uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 1, 2)
        if len(uv) == 0:
            return np.zeros((0, 2))
        if self.dist_coeffs.size == 0:
            k = self.camera_matrix
            x = (uv[:, 0, 0] - k[0, 2] - k[0, 1] * (uv[:, 0, 1] - k[1, 2]) / k[1, 1]) / k[0, 0]
            y = (uv[:, 0, 1] - k[1, 2]) / k[1, 1]
            return np.column_stack((x, y))
        if self._no_distortion:
            # what OpenCV computes with all-zero coefficients, bit for bit (it multiplies by 1/f; its distortion
            # step, tilt and rectification are then exact identities, and a non-finite coordinate makes both
            # NaN), without its per-point iteration
            k = self.camera_matrix
            out = np.empty((len(uv), 2))
            np.multiply(uv[:, 0, 0] - k[0, 2], 1.0 / k[0, 0], out=out[:, 0])
            np.multiply(uv[:, 0, 1] - k[1, 2], 1.0 / k[1, 1], out=out[:, 1])
            bad = ~np.isfinite(out.sum(axis=1))
            if bad.any():
                out[bad] = np.nan
            return out
        out = undistort_points_iter(uv, self.camera_matrix, self.dist_coeffs, _UNDISTORT_CRITERIA)
        return out.reshape(-1, 2)

    def projectable_radius(self) -> float:
        """The largest normalised radius the distortion maps one-to-one (at most twice the image corner's).

        A fitted lens polynomial is valid over the image; far outside it, it turns over and folds distant points
        back into the image (a plant beside the camera painted across the middle). Points beyond this radius are
        not projected (:meth:`CameraModel.tractor_to_pixel` gives NaN for them).
        """
        key = (self.camera_matrix.tobytes(), self.dist_coeffs.tobytes(), self.width_px, self.height_px)
        cached = _RADIUS_CACHE.get(key)
        if cached is not None:
            return cached
        w, h = self.width_px, self.height_px
        pinhole = math.hypot(max(self.cx, w - self.cx) / self.fx, max(self.cy, h - self.cy) / self.fy)
        try:
            corners = np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])
            r_corner = float(np.nanmax(np.linalg.norm(self.undistort_to_normalized(corners), axis=1)))
        except Exception:  # noqa: BLE001 - a lens that cannot be inverted at its corners: the pinhole corner
            r_corner = pinhole
        if not math.isfinite(r_corner) or r_corner <= 0:
            r_corner = pinhole
        r = np.linspace(1e-4, 2.0 * r_corner, 4000)
        rd = np.linalg.norm(self.distort_normalized(np.column_stack((r, np.zeros_like(r))))
                            - self.distort_normalized(np.zeros((1, 2))), axis=1)
        turning = np.flatnonzero(np.diff(rd) <= 0)
        value = float(r[turning[0]]) if turning.size else float(r[-1])
        if len(_RADIUS_CACHE) > 64:
            _RADIUS_CACHE.clear()
        _RADIUS_CACHE[key] = value
        return value

    def distort_normalized(self, xy_norm: np.ndarray) -> np.ndarray:
        """Normalised coordinates ``(N, 2)`` → pixels ``(N, 2)``, OpenCV's model (as ``cv2.projectPoints``)."""
        xy = np.asarray(xy_norm, dtype=np.float64).reshape(-1, 2)
        x, y = xy[:, 0], xy[:, 1]
        d = np.zeros(14)
        d[: self.dist_coeffs.size] = self.dist_coeffs
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d[:12]
        if self.dist_coeffs.size > 12:
            raise ValueError("tilted-sensor distortion (14 terms) is not supported for projection")
        r2 = x * x + y * y
        radial = (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r2**2
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r2**2
        k = self.camera_matrix
        u = k[0, 0] * xd + k[0, 1] * yd + k[0, 2]
        v = k[1, 1] * yd + k[1, 2]
        return np.column_stack((u, v))
