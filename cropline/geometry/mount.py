"""The camera's pose on the tractor: the paper's Eq. 4, generalised to roll and yaw.

The paper rotates camera points about the tractor's lateral ``X`` axis by the pitch and adds the mount
translation: ``P_tractor = R · P_camera + t``. Here ``R = R_z(yaw) · R_x(-pitch) · R_0 · R_z'(roll)``:

* ``R_0`` maps OpenCV camera axes onto the tractor's for a level camera looking straight ahead
  (camera ``x`` → tractor ``X``, camera ``y`` (down) → ``-Z``, camera ``z`` (optical axis) → ``Y``);
* ``roll_deg`` turns the camera about its own optical axis (positive: the image content turns counter-clockwise,
  i.e. the camera turns clockwise seen from behind);
* ``pitch_deg`` is the **down-tilt**: positive points the optical axis below the horizon (the paper's 30°);
* ``yaw_deg`` turns the camera about the tractor's vertical ``Z`` axis, positive to the **left**
  (counter-clockwise seen from above, right-handed about ``+Z``);
* ``t = (lateral_mm, forward_mm, height_mm)``: the optical centre in the tractor frame.
See :mod:`cropline.geometry.frames` for the frames themselves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Camera axes in tractor coordinates for a level, forward-looking camera (columns: camera x, y, z).
_TRACTOR_FROM_CAMERA_LEVEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits on the tractor and how it is turned (mm, degrees)."""

    height_mm: float
    pitch_deg: float
    roll_deg: float = 0.0
    yaw_deg: float = 0.0
    lateral_mm: float = 0.0
    forward_mm: float = 0.0

    def __post_init__(self) -> None:
        for name in ("height_mm", "pitch_deg", "roll_deg", "yaw_deg", "lateral_mm", "forward_mm"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
            object.__setattr__(self, name, value)
        if self.height_mm <= 0:
            raise ValueError(f"height_mm must be positive (the camera is above the ground), got {self.height_mm}")
        if not -90.0 < self.pitch_deg <= 90.0:
            raise ValueError(f"pitch_deg must be in (-90, 90], got {self.pitch_deg}")

    @property
    def rotation_tractor_from_camera(self) -> np.ndarray:
        """Shape ``(3, 3)``: camera-frame directions → tractor-frame directions."""
        return (_rot_z(math.radians(self.yaw_deg)) @ _rot_x(-math.radians(self.pitch_deg))
                @ _TRACTOR_FROM_CAMERA_LEVEL @ _rot_z(math.radians(self.roll_deg)))

    @property
    def position_tractor_mm(self) -> np.ndarray:
        """Shape ``(3,)``: the optical centre in the tractor frame."""
        return np.array([self.lateral_mm, self.forward_mm, self.height_mm])

    @property
    def tractor_from_camera(self) -> np.ndarray:
        """Shape ``(4, 4)`` homogeneous transform, ``P_tractor = T @ P_camera`` (the paper's Eq. 4)."""
        t = np.eye(4)
        t[:3, :3] = self.rotation_tractor_from_camera
        t[:3, 3] = self.position_tractor_mm
        return t

    @property
    def camera_from_tractor(self) -> np.ndarray:
        """Shape ``(4, 4)``: the inverse of :attr:`tractor_from_camera`."""
        r = self.rotation_tractor_from_camera
        t = np.eye(4)
        t[:3, :3] = r.T
        t[:3, 3] = -r.T @ self.position_tractor_mm
        return t
