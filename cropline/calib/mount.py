"""The camera's pose on the tractor: from measured values, or from a checkerboard lying flat on the ground at a
measured place in front of the tractor.

Ground board. The board's corners are known in the tractor frame (``tractor_from_board`` from its measured
placement); their detected pixels give ``camera_from_board`` by PnP (``cv2.solvePnP``, IPPE for a plane, then
Levenberg–Marquardt ``solvePnPRefineLM``), so ``tractor_from_camera = tractor_from_board @ board_from_camera``.
Its rotation is decomposed in exactly :mod:`cropline.geometry.mount`'s convention
``R = R_z(yaw) · R_x(−pitch) · R_0 · R_z'(roll)``: since ``R_0 R_z'(roll) R_0ᵀ = R_y(roll)``,
``R R_0ᵀ = R_z(yaw) R_x(−pitch) R_y(roll)``, a z-x-y Euler sequence read off directly (:func:`mount_from_pose`).
The standard deviation of every mount value is propagated from the PnP covariance (the residual's variance
times ``(JᵀJ)⁻¹``): a far, small board gives a loose pitch, and the numbers say so.

pycolmap's RANSAC absolute-pose estimator (the ``[colmap]`` extra) is not used: checkerboard correspondences
come out of the detector already validated as a full grid, so there are no outliers for RANSAC to remove, and
its refinement minimises the same reprojection error as OpenCV's LM.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from cropline.calib.board import Board
from cropline.calib.corners import DetectorOptions, detect_board
from cropline.calib.images import read_grey
from cropline.errors import InputError
from cropline.geometry.camera import CameraModel
from cropline.geometry.camfile import MOUNT_FIELDS, CameraFile, save_camera_file
from cropline.geometry.footprint import DEFAULT_MAX_RANGE_MM, Footprint, exact_footprint
from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.geometry.mount import _TRACTOR_FROM_CAMERA_LEVEL, CameraMount

# Finite-difference step for propagating the pose covariance to the mount values (rad for rvec, mm for tvec).
_JAC_STEP = 1e-6
# A forward-looking guidance camera is never turned more than this from the direction of travel; a solve beyond it
# means the board's placement was given wrong (half a turn off), not that the camera looks backward.
_MAX_YAW_DEG = 90.0


@dataclass(frozen=True)
class GroundBoardPlacement:
    """A board lying flat on the ground (tractor ``Z = 0``), printed side up.

    ``origin_xy_tractor_mm`` is the tractor-frame position of the board's origin corner (the inner corner next to
    the black outer squares). ``heading_deg`` is the angle of the board's ``+X`` axis from the tractor's ``+X``
    (right), counter-clockwise seen from above. At heading 0, seen from the tractor, the origin is the far-left
    inner corner: ``X`` runs to the right and the board's ``Y`` runs back toward the tractor.
    """

    origin_xy_tractor_mm: tuple[float, float]
    heading_deg: float = 0.0

    @classmethod
    def from_centre(cls, board: Board, centre_xy_tractor_mm: tuple[float, float],
                    heading_deg: float = 0.0) -> GroundBoardPlacement:
        """Place the board by the centre of its inner-corner grid instead of its origin corner."""
        r = cls((0.0, 0.0), heading_deg).tractor_from_board[:2, :2]
        origin = np.asarray(centre_xy_tractor_mm, dtype=np.float64) - r @ (np.array(board.size_mm) / 2)
        return cls((float(origin[0]), float(origin[1])), heading_deg)

    @property
    def tractor_from_board(self) -> np.ndarray:
        """Shape ``(4, 4)``: board frame → tractor frame (board ``Z`` points down, into the ground)."""
        a = math.radians(self.heading_deg)
        c, s = math.cos(a), math.sin(a)
        t = np.eye(4)
        t[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
        t[:2, 3] = self.origin_xy_tractor_mm
        return t


@dataclass(frozen=True)
class MountStd:
    """One standard deviation of each mount value (mm, degrees), from the PnP covariance."""

    height_mm: float
    pitch_deg: float
    roll_deg: float
    yaw_deg: float
    lateral_mm: float
    forward_mm: float


@dataclass(frozen=True)
class MountSolution:
    """A mount solved from a ground board: the mount, its uncertainty and the fit's reprojection RMS (px)."""

    mount: CameraMount
    std: MountStd
    rms_px: float
    camera_from_board: np.ndarray
    n_images: int


def mount_from_pose(tractor_from_camera: np.ndarray) -> CameraMount:
    """Decompose a ``(4, 4)`` (or ``(3, 4)``) ``tractor_from_camera`` into :class:`CameraMount` values.

    Exact inverse of :attr:`CameraMount.tractor_from_camera` for pitch in (−90°, 90°); at 90° (looking straight
    down) yaw and roll turn about the same axis and the whole turn is given to yaw.
    """
    t = np.asarray(tractor_from_camera, dtype=np.float64)
    m = t[:3, :3] @ _TRACTOR_FROM_CAMERA_LEVEL.T  # = Rz(yaw) Rx(-pitch) Ry(roll)
    alpha = math.asin(float(np.clip(m[2, 1], -1.0, 1.0)))
    if math.cos(alpha) > 1e-9:
        roll = math.atan2(-m[2, 0], m[2, 2])
        yaw = math.atan2(-m[0, 1], m[1, 1])
    else:  # gimbal lock: Rz(yaw) Rx(±90°) Ry(roll) depends on yaw ± roll only
        roll = 0.0
        yaw = math.atan2(m[1, 0], m[0, 0])
    return CameraMount(height_mm=float(t[2, 3]), pitch_deg=-math.degrees(alpha), roll_deg=math.degrees(roll),
                       yaw_deg=math.degrees(yaw), lateral_mm=float(t[0, 3]), forward_mm=float(t[1, 3]))


def _pose(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))[0]
    t[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return t


def _mount_vector(rvec: np.ndarray, tvec: np.ndarray, tractor_from_board: np.ndarray) -> np.ndarray:
    m = mount_from_pose(tractor_from_board @ np.linalg.inv(_pose(rvec, tvec)))
    return np.array([getattr(m, f) for f in MOUNT_FIELDS])


def solve_mount(intrinsics: CameraIntrinsics, corners_uv_px: np.ndarray, board: Board,
                placement: GroundBoardPlacement, *, n_images: int = 1) -> MountSolution:
    """Mount from one board on the ground: corners ``(rows·cols, 2)`` px in canonical order → :class:`MountSolution`."""
    obj = board.object_points_mm().astype(np.float64)
    img = np.asarray(corners_uv_px, dtype=np.float64).reshape(-1, 1, 2)
    k, dist = intrinsics.camera_matrix, intrinsics.dist_coeffs
    ok, rvec, tvec = cv2.solvePnP(obj, img, k, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise InputError("PnP found no pose for the ground board", hint="check the board size and the camera file")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, k, dist, rvec, tvec,
                                      criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
    proj, jac = cv2.projectPoints(obj, rvec, tvec, k, dist)
    res = (img - proj).reshape(-1)
    rms = float(np.sqrt(np.mean(res.reshape(-1, 2) ** 2) * 2))
    j6 = jac[:, :6]
    dof = max(res.size - 6, 1)
    cov_pose = float(res @ res) / dof * np.linalg.inv(j6.T @ j6)
    tractor_from_board = placement.tractor_from_board
    base = _mount_vector(rvec, tvec, tractor_from_board)
    d = np.zeros((6, 6))
    for i in range(6):
        step = np.zeros(6)
        step[i] = _JAC_STEP
        plus = _mount_vector(rvec.reshape(3) + step[:3], tvec.reshape(3) + step[3:], tractor_from_board)
        d[:, i] = (plus - base) / _JAC_STEP
    std = np.sqrt(np.clip(np.diag(d @ cov_pose @ d.T), 0, None))
    mount = mount_from_pose(tractor_from_board @ np.linalg.inv(_pose(rvec, tvec)))
    if mount.height_mm <= 0:
        raise InputError(f"the solved camera is {mount.height_mm:.0f} mm above the ground, i.e. below it",
                         hint="check the board's measured position and heading, and that it lies flat")
    if abs(mount.yaw_deg) > _MAX_YAW_DEG:
        raise InputError(f"the solved camera faces backward (yaw {mount.yaw_deg:.0f}°)", field="--board-heading-deg",
                         hint="the board's heading or origin corner is probably half a turn off: the origin is the "
                              "inner corner next to the black corner squares")
    return MountSolution(mount, MountStd(*map(float, std)), rms, _pose(rvec, tvec), n_images)


def solve_mount_from_images(intrinsics: CameraIntrinsics, images: Sequence[str | Path], board: Board,
                            placement: GroundBoardPlacement, *,
                            detector: DetectorOptions = DetectorOptions()) -> MountSolution:
    """Mount from one or more images of the same board on the ground, tractor standing still.

    Several frames are averaged corner by corner (less noise); each must show the whole board.
    """
    if not images:
        raise InputError("no image of the ground board given")
    if not board.orientation_unique:
        raise InputError(f"a {board.cols}x{board.rows} board looks the same turned half round, so its origin corner "
                         "is ambiguous on the ground", field="--board",
                         hint="use a board with one odd and one even inner-corner count, e.g. 9x6 or 7x4")
    found = []
    for path in images:
        grey = read_grey(path)
        if (grey.shape[1], grey.shape[0]) != intrinsics.size:
            raise InputError(f"is {grey.shape[1]}x{grey.shape[0]} but the camera file is for "
                             f"{intrinsics.width_px}x{intrinsics.height_px}", path=path)
        view = detect_board(grey, board, detector)
        if view is None:
            raise InputError(f"no {board.cols}x{board.rows} board found", path=path,
                             hint="the whole board, with its white border, must be in view")
        found.append(view.corners_uv_px)
    return solve_mount(intrinsics, np.mean(found, axis=0), board, placement, n_images=len(found))


@dataclass(frozen=True)
class GroundRow:
    """Ground resolution along one image row, at the centre column.

    ``forward_mm`` is the tractor-frame ``Y`` the row sees; ``across``/``along`` are mm per pixel step in ``u``/``v``.
    """

    label: str
    v_px: float
    forward_mm: float
    across_mm_per_px: float
    along_mm_per_px: float


def ground_rows(model: CameraModel, footprint: Footprint) -> tuple[GroundRow, ...]:
    """mm per pixel at the near (bottom) row, the centre row and the far row (top, or the range limit)."""
    w, h = model.intrinsics.size
    u = model.intrinsics.cx
    far_uv = model.ground_to_pixel(np.array([[model.mount.lateral_mm, footprint.far_mm]]))[0]
    v_far = float(np.clip(far_uv[1], 0.5, h - 0.5)) if np.isfinite(far_uv[1]) else 0.5
    v_near = h - 0.5
    rows = []
    for label, v in (("near", v_near), ("centre", 0.5 * h), ("far", v_far)):
        uv = np.array([[u, v]])
        g = model.pixel_to_ground(uv)[0]
        res = model.ground_resolution_mm_per_px(uv)[0]
        rows.append(GroundRow(label, v, float(g[1]), float(res[0]), float(res[1])))
    return tuple(rows)


def view_geometry(model: CameraModel, max_range_mm: float = DEFAULT_MAX_RANGE_MM
                  ) -> tuple[Footprint, tuple[GroundRow, ...]]:
    """The footprint of the view and the near/centre/far ground resolution, for the mount report."""
    fp = exact_footprint(model, max_range_mm=max_range_mm)
    return fp, ground_rows(model, fp)


def write_mount(camera: CameraFile, mount: CameraMount, out_path: str | Path, *, fmt: str, force: bool,
                note: str = "") -> Path:
    """Write ``camera`` with ``mount`` into ``out_path`` (OpenCV or ROS format, atomically)."""
    if not CameraModel(camera.intrinsics, mount).sees_ground():
        raise InputError(f"pitch {mount.pitch_deg:g}° puts the horizon below the image bottom: the camera sees no "
                         "ground", field="--pitch-deg", hint="pitch is the down-tilt in degrees, positive looks down")
    metadata = dict(camera.metadata)
    if note:
        metadata["notes"] = note
    updated = replace(camera, mount=mount, metadata=metadata)
    return save_camera_file(updated, out_path, fmt=fmt, force=force)
