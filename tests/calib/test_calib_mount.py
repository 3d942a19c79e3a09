"""The mount: decomposition round trips in CameraMount's convention, and the solve from a rendered ground board."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from cropline.calib.board import Board
from cropline.calib.mount import (
    GroundBoardPlacement,
    mount_from_pose,
    solve_mount,
    solve_mount_from_images,
    view_geometry,
)
from cropline.calib.synthetic import render_ground_board
from cropline.errors import InputError
from cropline.geometry import CameraIntrinsics, CameraModel, CameraMount

D435 = CameraIntrinsics.from_pinhole(421.5221, 411.4589, 332.4565, 249.8554, 640, 480, (-0.05, 0.01, 0, 0, 0))
TRUE_MOUNT = CameraMount(height_mm=2480, pitch_deg=29.0, roll_deg=0.8, yaw_deg=-1.2, lateral_mm=35, forward_mm=-150)
GROUND_BOARD = Board(9, 6, 200.0)


def test_decomposition_round_trips():
    rng = np.random.default_rng(0)
    cases = [CameraMount(2500, 30), CameraMount(1000, 89.5, 3, 10), CameraMount(900, -20, -5, 170, 10, 20)]
    cases += [CameraMount(rng.uniform(500, 3000), rng.uniform(-60, 85), rng.uniform(-20, 20), rng.uniform(-90, 90),
                          rng.uniform(-500, 500), rng.uniform(-2000, 500)) for _ in range(20)]
    for m in cases:
        back = mount_from_pose(m.tractor_from_camera)
        for name in ("height_mm", "pitch_deg", "roll_deg", "yaw_deg", "lateral_mm", "forward_mm"):
            assert getattr(back, name) == pytest.approx(getattr(m, name), abs=1e-9), name
        np.testing.assert_allclose(back.tractor_from_camera, m.tractor_from_camera, atol=1e-12)


def test_decomposition_at_gimbal_lock_keeps_the_rotation():
    m = CameraMount(1500, 90.0, roll_deg=12.0, yaw_deg=5.0)
    np.testing.assert_allclose(mount_from_pose(m.tractor_from_camera).tractor_from_camera, m.tractor_from_camera,
                               atol=1e-9)


def _ground_view(seed: int):
    model = CameraModel(D435, TRUE_MOUNT)
    placement = GroundBoardPlacement.from_centre(GROUND_BOARD, (100.0, 2800.0), 3.0)
    view = render_ground_board(GROUND_BOARD, model, placement, blur_sigma_px=0.8, noise_sigma=2.0, supersample=3,
                               rng=np.random.default_rng(seed))
    return view, placement


def test_mount_from_a_ground_board_recovers_pitch_and_height(tmp_path):
    view, placement = _ground_view(0)
    path = tmp_path / "ground.png"
    cv2.imwrite(str(path), view.image)
    sol = solve_mount_from_images(D435, [path], GROUND_BOARD, placement)
    m = sol.mount
    assert abs(m.pitch_deg - TRUE_MOUNT.pitch_deg) < 0.2
    assert abs(m.height_mm - TRUE_MOUNT.height_mm) < 10
    assert abs(m.roll_deg - TRUE_MOUNT.roll_deg) < 0.3 and abs(m.yaw_deg - TRUE_MOUNT.yaw_deg) < 0.3
    assert abs(m.lateral_mm - TRUE_MOUNT.lateral_mm) < 15 and abs(m.forward_mm - TRUE_MOUNT.forward_mm) < 15
    assert sol.rms_px < 0.3
    assert 0 < sol.std.pitch_deg < 0.2 and 0 < sol.std.height_mm < 10


def test_exact_corners_give_the_exact_mount():
    view, placement = _ground_view(1)
    sol = solve_mount(D435, view.corners_uv_px, GROUND_BOARD, placement)
    assert sol.mount.pitch_deg == pytest.approx(TRUE_MOUNT.pitch_deg, abs=1e-6)
    assert sol.mount.height_mm == pytest.approx(TRUE_MOUNT.height_mm, abs=1e-4)


def test_a_board_placement_half_a_turn_off_is_caught():
    view, placement = _ground_view(2)
    turned = GroundBoardPlacement(placement.origin_xy_tractor_mm, placement.heading_deg + 180.0)
    with pytest.raises(InputError, match="faces backward"):
        solve_mount(D435, view.corners_uv_px, GROUND_BOARD, turned)


def test_symmetric_board_is_refused(tmp_path):
    with pytest.raises(InputError, match="ambiguous"):
        solve_mount_from_images(D435, [tmp_path / "x.png"], Board(8, 6, 200), GroundBoardPlacement((0, 3000)))


def test_view_geometry_rows_are_ordered():
    fp, rows = view_geometry(CameraModel(D435, CameraMount(2500, 30)))
    near, centre, far = rows
    assert near.forward_mm < centre.forward_mm < far.forward_mm
    assert near.across_mm_per_px < centre.across_mm_per_px < far.across_mm_per_px
    assert fp.near_mm == pytest.approx(near.forward_mm, rel=0.01)
