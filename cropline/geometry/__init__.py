"""Camera geometry: intrinsics, the mount on the tractor, pixel ↔ ground mapping, the view's footprint.

Frames and the sign convention are defined once in :mod:`cropline.geometry.frames`.
"""

from cropline.geometry.camera import CameraModel
from cropline.geometry.camfile import CameraFile, load_camera_file, save_camera_file
from cropline.geometry.footprint import Footprint, exact_footprint, paper_footprint
from cropline.geometry.frames import (
    RowLineTractor,
    field_from_tractor_xy,
    offset_from_field_pose,
    offset_from_row_line,
    row_line_from_field_pose,
    tractor_from_field_xy,
)
from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.geometry.mount import CameraMount

__all__ = [
    "CameraFile", "CameraIntrinsics", "CameraModel", "CameraMount", "Footprint", "RowLineTractor",
    "exact_footprint", "field_from_tractor_xy", "load_camera_file", "offset_from_field_pose",
    "offset_from_row_line", "paper_footprint", "row_line_from_field_pose", "save_camera_file",
    "tractor_from_field_xy",
]
