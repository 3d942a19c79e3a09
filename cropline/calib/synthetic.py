"""Synthetic checkerboard views with known intrinsics, distortion and poses: ground truth for calibration tests.

Each output pixel is traced back through OpenCV's distortion model to a viewing ray and intersected with the
board plane; ``supersample²`` sub-pixel samples per pixel are box-averaged (anti-aliasing), then optional
Gaussian blur (a soft lens) and Gaussian noise (sensor) are added. The true corner positions come from the same
model (``cv2.projectPoints``), so detector and calibration errors can be measured exactly.

Pixel convention: pixel ``(col, row)`` is sampled at ``uv = (col, row)`` — pixel *centres* at integer
coordinates, the convention of OpenCV's corner detectors and of every camera matrix ``cv2.calibrateCamera``
returns. (Against :mod:`cropline.geometry.frames`' "origin at the top-left corner of the top-left pixel" this
is a shift of half a pixel, which a calibrated ``cx, cy`` already contains.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from cropline.calib.board import Board
from cropline.calib.mount import GroundBoardPlacement
from cropline.geometry.camera import CameraModel
from cropline.geometry.intrinsics import CameraIntrinsics, undistort_points_iter

# Printed-board grey levels (0-255): real prints are never pure black/white, and a target that is not
# saturated exercises the detectors' adaptive thresholds.
DEFAULT_BLACK = 30.0
DEFAULT_WHITE = 220.0
DEFAULT_BACKGROUND = 110.0
# White border around the squares, in squares: OpenCV's classic detector needs a quiet zone of about one square.
DEFAULT_MARGIN_SQUARES = 1.0
# Newton steps that polish OpenCV's iterative undistortion, so strong distortion at the image corners is exact.
_NEWTON_STEPS = 3
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


@dataclass(frozen=True)
class SyntheticView:
    """One rendered view and its truth.

    Attributes:
        image: shape ``(H, W)`` uint8, grey.
        corners_uv_px: shape ``(rows·cols, 2)`` float64, true inner corners in the board's canonical order.
        camera_from_board: shape ``(4, 4)``, ``P_camera_mm = T @ P_board_mm``.
    """

    image: np.ndarray
    corners_uv_px: np.ndarray
    camera_from_board: np.ndarray


def project_corners(board: Board, intrinsics: CameraIntrinsics, camera_from_board: np.ndarray) -> np.ndarray:
    """True inner corners in the image, shape ``(rows·cols, 2)`` float64 px (``cv2.projectPoints``)."""
    rvec, _ = cv2.Rodrigues(np.asarray(camera_from_board[:3, :3], dtype=np.float64))
    uv, _ = cv2.projectPoints(board.object_points_mm().astype(np.float64), rvec,
                              np.asarray(camera_from_board[:3, 3], dtype=np.float64),
                              intrinsics.camera_matrix, intrinsics.dist_coeffs)
    return uv.reshape(-1, 2)


def _undistort_exact(intrinsics: CameraIntrinsics, uv_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(N, 2)`` → normalised coordinates ``(N, 2)`` and the distortion Jacobians ``(N, 2, 2)`` there."""
    uv = uv_px.reshape(-1, 1, 2).astype(np.float64)
    if intrinsics.dist_coeffs.size:
        xy = undistort_points_iter(uv, intrinsics.camera_matrix, intrinsics.dist_coeffs,
                                   _UNDISTORT_CRITERIA).reshape(-1, 2)
    else:
        xy = cv2.undistortPoints(uv, intrinsics.camera_matrix, None).reshape(-1, 2)
    h = 1e-6

    def jac(p: np.ndarray) -> np.ndarray:
        jx = (intrinsics.distort_normalized(p + [h, 0]) - intrinsics.distort_normalized(p - [h, 0])) / (2 * h)
        jy = (intrinsics.distort_normalized(p + [0, h]) - intrinsics.distort_normalized(p - [0, h])) / (2 * h)
        return np.stack((jx, jy), axis=2)  # (N, 2 outputs, 2 inputs)

    for _ in range(_NEWTON_STEPS):
        j = jac(xy)
        err = intrinsics.distort_normalized(xy) - uv_px.reshape(-1, 2)
        xy = xy - np.linalg.solve(j, err[:, :, None])[:, :, 0]
    return xy, jac(xy)


def _paper_bbox(board: Board, intrinsics: CameraIntrinsics, camera_from_board: np.ndarray,
                limits: tuple[float, float, float], pad_px: float) -> tuple[int, int, int, int]:
    """Pixel box ``(u0, v0, u1, v1)`` (end-exclusive) holding the board's paper; the whole image when unsure."""
    w, h = intrinsics.size
    lo, hi_x, hi_y = limits
    n = 32
    edge = np.concatenate([np.linspace(0, 1, n, endpoint=False)])
    sx = np.concatenate((lo + edge * (hi_x - lo), np.full(n, hi_x), hi_x - edge * (hi_x - lo), np.full(n, lo)))
    sy = np.concatenate((np.full(n, lo), lo + edge * (hi_y - lo), np.full(n, hi_y), hi_y - edge * (hi_y - lo)))
    pts = np.column_stack((sx, sy, np.zeros(4 * n))) * board.square_mm
    cam = pts @ camera_from_board[:3, :3].T + camera_from_board[:3, 3]
    xy = cam[:, :2] / np.maximum(cam[:, 2:3], 1e-9)
    # the distortion polynomial folds back far outside the field of view: only trust the box within it
    if np.any(cam[:, 2] <= 0) or np.max(np.abs(xy)) > 1.5 * max(w / intrinsics.fx, h / intrinsics.fy):
        return 0, 0, w, h
    uv = intrinsics.distort_normalized(xy)
    u0, v0 = np.floor(uv.min(axis=0) - pad_px).astype(int)
    u1, v1 = np.ceil(uv.max(axis=0) + pad_px + 1).astype(int)
    return max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)


def render_board(board: Board, intrinsics: CameraIntrinsics, camera_from_board: np.ndarray, *,
                 blur_sigma_px: float = 0.0, noise_sigma: float = 0.0, supersample: int = 4,
                 black: float = DEFAULT_BLACK, white: float = DEFAULT_WHITE,
                 background: float = DEFAULT_BACKGROUND, margin_squares: float = DEFAULT_MARGIN_SQUARES,
                 rng: np.random.Generator | None = None) -> SyntheticView:
    """Render ``board`` seen by ``intrinsics`` at pose ``camera_from_board`` (shape ``(4, 4)``, mm).

    ``noise_sigma`` is in grey levels (0-255); ``blur_sigma_px`` is a Gaussian's sigma in pixels.
    Pixels whose ray misses the board's paper (or hits the plane behind the camera) get ``background``.
    """
    w, h = intrinsics.size
    t = np.asarray(camera_from_board, dtype=np.float64)
    homography = np.column_stack((t[:3, 0], t[:3, 1], t[:3, 3]))  # (X, Y, 1)_board -> (x, y, 1)_normalised
    board_from_norm = np.linalg.inv(homography)
    lo, hi_x, hi_y = -1.0 - margin_squares, board.cols + margin_squares, board.rows + margin_squares
    u0, v0, u1, v1 = _paper_bbox(board, intrinsics, t, (lo, hi_x, hi_y), pad_px=3 * blur_sigma_px + 2)
    img = np.full((h, w), float(background))
    if u1 > u0 and v1 > v0:
        cols_px, rows_px = np.meshgrid(np.arange(u0, u1, dtype=np.float64), np.arange(v0, v1, dtype=np.float64))
        uv = np.column_stack((cols_px.ravel(), rows_px.ravel()))
        xy, jac = _undistort_exact(intrinsics, uv)
        # board-plane homogeneous point of a sub-pixel sample: q = q0 + du * q_u + dv * q_v (exact to first order
        # in the distortion over one pixel, exact in the homography)
        step = np.linalg.inv(jac)  # pixel step -> normalised step, (N, 2, 2)
        q0 = np.column_stack((xy, np.ones(len(xy)))) @ board_from_norm.T
        q_u = step[:, :, 0] @ board_from_norm[:, :2].T
        q_v = step[:, :, 1] @ board_from_norm[:, :2].T
        offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
        acc = np.zeros(len(uv))
        for du in offsets:
            for dv in offsets:
                q = q0 + du * q_u + dv * q_v
                with np.errstate(divide="ignore", invalid="ignore"):
                    inv_w = np.where(q[:, 2] > 0, 1.0 / (q[:, 2] * board.square_mm), np.nan)
                sx, sy = q[:, 0] * inv_w, q[:, 1] * inv_w
                with np.errstate(invalid="ignore"):
                    on_paper = (sx >= lo) & (sx < hi_x) & (sy >= lo) & (sy < hi_y)
                    in_squares = (sx >= -1) & (sx < board.cols) & (sy >= -1) & (sy < board.rows)
                dark = in_squares & board.is_black(np.nan_to_num(sx), np.nan_to_num(sy))
                acc += np.where(dark, black, np.where(on_paper, white, background))
        img[v0:v1, u0:u1] = (acc / supersample**2).reshape(v1 - v0, u1 - u0)
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    if noise_sigma > 0:
        rng = np.random.default_rng() if rng is None else rng
        img = img + rng.normal(0.0, noise_sigma, img.shape)
    image = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return SyntheticView(image, project_corners(board, intrinsics, t), t)


def _rotation(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    rvec = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis) * angle_rad
    return cv2.Rodrigues(rvec)[0]


def random_board_poses(board: Board, intrinsics: CameraIntrinsics, n_views: int, *,
                       rng: np.random.Generator, max_tilt_deg: float = 45.0, fill: tuple[float, float] = (0.35, 0.7),
                       margin_px: float = 10.0, max_tries: int = 10_000) -> list[np.ndarray]:
    """``n_views`` poses ``camera_from_board`` (each ``(4, 4)``, mm) that keep the whole board in the image.

    The board's centre is aimed at a uniformly drawn image point, so corners cover the frame (the edges and
    corners are where distortion is observable); it is tilted about a random in-plane axis by up to
    ``max_tilt_deg`` (tilt is what makes the focal length observable) and sized to span ``fill`` of the image width.
    """
    w, h = intrinsics.size
    obj = board.object_points_mm().astype(np.float64)
    centre = np.array([*np.array(board.size_mm) / 2, 0.0])
    span_mm = float(np.hypot(*board.size_mm)) + 2 * board.square_mm
    poses: list[np.ndarray] = []
    for _ in range(max_tries):
        if len(poses) == n_views:
            return poses
        tilt = math.radians(rng.uniform(0.15, 1.0) * max_tilt_deg)
        axis_angle = rng.uniform(0, 2 * math.pi)
        spin = math.radians(rng.uniform(-30, 30))
        rot = _rotation([math.cos(axis_angle), math.sin(axis_angle), 0.0], tilt) @ _rotation([0, 0, 1.0], spin)
        depth = intrinsics.fx * span_mm / (rng.uniform(*fill) * w)
        target = np.array([rng.uniform(0.1, 0.9) * w, rng.uniform(0.1, 0.9) * h])
        ray = intrinsics.undistort_to_normalized(target[None])[0]
        t = np.eye(4)
        t[:3, :3] = rot
        t[:3, 3] = np.array([ray[0], ray[1], 1.0]) * depth - rot @ centre
        cam = obj @ rot.T + t[:3, 3]
        if np.any(cam[:, 2] <= 0):
            continue
        uv = project_corners(board, intrinsics, t)
        # the paper's margin must be inside the image too, or the classic detector loses the quiet zone
        pad = margin_px + intrinsics.fx * board.square_mm * 1.5 / float(np.min(cam[:, 2]))
        if np.all((uv[:, 0] > pad) & (uv[:, 0] < w - pad) & (uv[:, 1] > pad) & (uv[:, 1] < h - pad)):
            poses.append(t)
    raise ValueError(f"found only {len(poses)} of {n_views} poses with the board in view; loosen fill or tilt")


def render_ground_board(board: Board, model: CameraModel, placement: GroundBoardPlacement,
                        **render_kwargs) -> SyntheticView:
    """A board lying on the ground, seen by the mounted camera ``model`` (keyword arguments as :func:`render_board`)."""
    camera_from_board = model.mount.camera_from_tractor @ placement.tractor_from_board
    return render_board(board, model.intrinsics, camera_from_board, **render_kwargs)
