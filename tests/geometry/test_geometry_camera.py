"""Pixel ↔ ground geometry against known answers and against OpenCV."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from cropline.geometry import (
    CameraIntrinsics,
    CameraModel,
    CameraMount,
    RowLineTractor,
    exact_footprint,
    field_from_tractor_xy,
    offset_from_field_pose,
    offset_from_row_line,
    paper_footprint,
    row_line_from_field_pose,
    tractor_from_field_xy,
)
from cropline.geometry.camera import PIXEL_CENTRE_OFFSET

D435 = CameraIntrinsics.from_pinhole(421.5221, 411.4589, 332.4565, 249.8554, 640, 480)
DISTORTED = CameraIntrinsics.from_pinhole(535.9, 535.9, 342.3, 235.6, 640, 480,
                                          (-0.26637, -0.03859, 0.001783, -0.000281, 0.23839))

MOUNTS = [
    CameraMount(height_mm=2500, pitch_deg=30),
    CameraMount(height_mm=1200, pitch_deg=10, roll_deg=2.0, yaw_deg=-3.0, lateral_mm=150, forward_mm=900),
    CameraMount(height_mm=3000, pitch_deg=45, roll_deg=-4.0, yaw_deg=5.0, lateral_mm=-80, forward_mm=-300),
    CameraMount(height_mm=1800, pitch_deg=60, roll_deg=1.5, yaw_deg=2.5),
]


def _grid(intr: CameraIntrinsics, step: int = 8) -> np.ndarray:
    u, v = np.meshgrid(np.arange(0, intr.width_px + 1, step), np.arange(0, intr.height_px + 1, step))
    return np.column_stack((u.ravel(), v.ravel())).astype(np.float64)


@pytest.mark.parametrize("mount", MOUNTS)
@pytest.mark.parametrize("intr", [D435, DISTORTED], ids=["d435", "distorted"])
def test_pixel_ground_pixel_round_trip(mount: CameraMount, intr: CameraIntrinsics) -> None:
    model = CameraModel(intr, mount)
    uv = _grid(intr)
    xy = model.pixel_to_ground(uv)
    ok = np.isfinite(xy[:, 0])
    assert ok.sum() > 0.3 * len(uv)
    # keep rays that meet the ground within 50 m of the camera: farther, float64 range loses sub-micropixel detail
    near = ok & (np.linalg.norm(xy - mount.position_tractor_mm[:2], axis=1) < 50_000)
    back = model.ground_to_pixel(xy[near])
    err = np.abs(back - uv[near]).max()
    assert err < 1e-6, f"max round-trip error {err:.2e} px"


@pytest.mark.parametrize("mount", MOUNTS)
@pytest.mark.parametrize("intr", [D435, DISTORTED], ids=["d435", "distorted"])
def test_ground_to_pixel_matches_cv2_project_points(mount: CameraMount, intr: CameraIntrinsics) -> None:
    model = CameraModel(intr, mount)
    rng = np.random.default_rng(0)
    xy = np.column_stack((rng.uniform(-1500, 1500, 200), rng.uniform(mount.forward_mm + 1500, mount.forward_mm + 8000, 200)))
    ours = model.ground_to_pixel(xy)
    rvec, tvec = model.rvec_tvec_camera_from_tractor
    ref, _ = cv2.projectPoints(np.column_stack((xy, np.zeros(len(xy)))), rvec, tvec, intr.camera_matrix, intr.dist_coeffs)
    # the project's pixels have their origin at the image corner, OpenCV's at the first pixel's centre
    assert np.abs(ours - (ref.reshape(-1, 2) + PIXEL_CENTRE_OFFSET)).max() < 1e-6


def test_level_pitched_camera_known_answers() -> None:
    """Pitch 30°, height 2.5 m: the principal point sees the ground at h / tan(30°) straight ahead."""
    model = CameraModel(D435, CameraMount(height_mm=2500, pitch_deg=30))
    # the principal point in project pixels (corner origin) is (cx + 0.5, cy + 0.5)
    g = model.pixel_to_ground(np.array([[D435.cx + 0.5, D435.cy + 0.5]]))[0]
    assert g == pytest.approx([0.0, 2500 / math.tan(math.radians(30))], abs=1e-6)
    # a pixel right of centre lands right of the centre line (tractor +X is right)
    right = model.pixel_to_ground(np.array([[D435.cx + 100, D435.cy + 0.5]]))[0]
    assert right[0] > 0
    # the horizon: v = cy - fy tan(pitch)
    assert model.horizon_v_px() == pytest.approx(D435.cy + 0.5 - D435.fy * math.tan(math.radians(30)), abs=1e-9)
    # above the horizon there is no ground
    assert np.isnan(model.pixel_to_ground(np.array([[D435.cx, 0.0]]))).all()


def test_mount_transform_and_inverse() -> None:
    m = MOUNTS[2]
    t = m.tractor_from_camera
    assert np.allclose(t @ m.camera_from_tractor, np.eye(4))
    r = t[:3, :3]
    assert np.allclose(r @ r.T, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
    # pure pitch: rotation about the tractor's lateral X axis only (the paper's Eq. 4)
    p = CameraMount(height_mm=2500, pitch_deg=28.0).rotation_tractor_from_camera
    optical_axis = p[:, 2]
    assert optical_axis == pytest.approx([0.0, math.cos(math.radians(28)), -math.sin(math.radians(28))])
    assert p[:, 0] == pytest.approx([1.0, 0.0, 0.0])  # camera x stays the tractor's lateral axis


def test_sign_convention_offset_positive_when_implement_right_of_row() -> None:
    """The paper: positive offset = implement right of the row (shift left)."""
    # the row lies 100 mm to the LEFT of the tractor centre line → implement (at X=0) is right of it
    row = RowLineTractor(x0_mm=-100.0, slope=0.0)
    assert offset_from_row_line(row, (0.0, 0.0)) == pytest.approx(100.0)
    # a tractor 100 mm right of the row in the field sees the same
    assert offset_from_field_pose(100.0, 0.0) == pytest.approx(100.0)
    # tractor turned clockwise (heading +5°): the row runs toward -X ahead; a point ahead is farther right
    row = row_line_from_field_pose(0.0, 5.0)
    assert row.slope < 0 and row.heading_deg == pytest.approx(5.0)
    assert offset_from_field_pose(0.0, 5.0, (0.0, 2000.0)) == pytest.approx(2000 * math.tan(math.radians(5)))


def test_field_tractor_round_trip() -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform(-3000, 3000, (50, 2))
    f = field_from_tractor_xy(xy, 120.0, 5000.0, 7.0)
    assert np.allclose(tractor_from_field_xy(f, 120.0, 5000.0, 7.0), xy)
    # the row line through the tractor frame maps to field x = 0
    row = row_line_from_field_pose(120.0, 7.0)
    ys = np.linspace(0, 5000, 5)
    on_row = field_from_tractor_xy(np.column_stack((row.x_at(ys), ys)), 120.0, 5000.0, 7.0)
    assert np.allclose(on_row[:, 0], 0.0, atol=1e-9)


def test_footprint_paper_mount() -> None:
    model = CameraModel(D435, CameraMount(height_mm=2500, pitch_deg=30))
    fp = exact_footprint(model, max_range_mm=20_000)
    # the image's bottom edge (v = 480 in corner-origin pixels) is 479.5 in OpenCV's
    assert fp.near_mm == pytest.approx(2500 / math.tan(math.radians(30) + math.atan((479.5 - D435.cy) / D435.fy)), rel=1e-6)
    assert fp.far_clipped  # the horizon is in view at 30° with these intrinsics
    assert fp.width_near_mm == pytest.approx(3856, abs=5)
    paper = paper_footprint(2500, 30, 85, 58)
    assert paper.width_mm == pytest.approx(4581.7, abs=0.5) and paper.length_mm == pytest.approx(1246.6, abs=0.5)
    # a steeper camera sees a closed trapezoid, no clipping
    steep = exact_footprint(CameraModel(D435, CameraMount(height_mm=2500, pitch_deg=60)))
    assert not steep.far_clipped and steep.far_mm > steep.near_mm > 0
    assert steep.width_far_mm > steep.width_near_mm
