"""The renderer agrees with the project's camera model, and its images look like the board it claims."""

from __future__ import annotations

import numpy as np

from cropline.calib.board import Board
from cropline.calib.mount import GroundBoardPlacement
from cropline.calib.synthetic import project_corners, random_board_poses, render_board, render_ground_board
from cropline.geometry import CameraIntrinsics, CameraModel, CameraMount
from cropline.geometry.camera import PIXEL_CENTRE_OFFSET


def test_ground_board_corners_match_camera_model():
    intr = CameraIntrinsics.from_pinhole(421.5, 411.5, 332.5, 249.9, 640, 480, (-0.05, 0.01, 0, 0, 0))
    model = CameraModel(intr, CameraMount(2500, 30, 1.0, -2.0, 50, -100))
    board = Board(7, 4, 200)
    placement = GroundBoardPlacement.from_centre(board, (0, 3000), 5.0)
    corners_tractor = (board.object_points_mm().astype(float) @ placement.tractor_from_board[:3, :3].T
                       + placement.tractor_from_board[:3, 3])
    np.testing.assert_allclose(corners_tractor[:, 2], 0, atol=1e-9)  # flat on the ground
    np.testing.assert_allclose(corners_tractor[:, :2].mean(axis=0), (0, 3000), atol=1e-9)
    # the renderer and cv2's corner finder count pixels from pixel centres (OpenCV); the project's image frame
    # counts from the image corner, half a pixel apart (cropline.geometry.camera.PIXEL_CENTRE_OFFSET)
    via_model = model.ground_to_pixel(corners_tractor[:, :2]) - PIXEL_CENTRE_OFFSET
    via_render = render_ground_board(board, model, placement, supersample=1).corners_uv_px
    np.testing.assert_allclose(via_render, via_model, atol=1e-6)


def test_rendered_squares_have_the_right_colours():
    intr = CameraIntrinsics.from_pinhole(500, 500, 319.5, 239.5, 640, 480)
    board = Board(5, 4, 30)
    pose = np.eye(4)
    pose[:3, 3] = [-60, -45, 600]  # fronto-parallel, grid centred on the optical axis
    view = render_board(board, intr, pose, supersample=2)
    uv = project_corners(board, intr, pose)
    g = uv.reshape(4, 5, 2)
    centre_black = 0.25 * (g[0, 0] + g[0, 1] + g[1, 0] + g[1, 1])  # square (0, 0): black
    centre_white = 0.25 * (g[0, 1] + g[0, 2] + g[1, 1] + g[1, 2])  # square (1, 0): white
    at = lambda p: int(view.image[int(round(p[1])), int(round(p[0]))])  # noqa: E731
    assert at(centre_black) < 60 and at(centre_white) > 190
    assert view.image[5, 5] == 110  # background far from the paper


def test_random_poses_keep_the_board_in_view():
    intr = CameraIntrinsics.from_pinhole(536, 536, 342, 236, 640, 480, (-0.27, 0.06, 0, 0, 0))
    board = Board(9, 6, 25)
    poses = random_board_poses(board, intr, 10, rng=np.random.default_rng(3))
    for pose in poses:
        uv = project_corners(board, intr, pose)
        assert np.all((uv > 0) & (uv < [640, 480]))
    tilts = [np.degrees(np.arccos(abs(p[2, 2]))) for p in poses]
    assert max(tilts) > 15  # views are tilted, or the focal length would be unobservable
