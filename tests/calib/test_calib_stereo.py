"""Stereo: pairing by name, a synthetic rig with a known baseline, and OpenCV's stereo sample."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import need_real_data, true_camera

from cropline.calib.board import Board
from cropline.calib.intrinsics import ModelOptions
from cropline.calib.stereo import calibrate_stereo, pair_files
from cropline.calib.synthetic import project_corners, random_board_poses, render_board
from cropline.errors import InputError


def test_pairs_by_number_and_names_the_unpaired():
    left = [Path("l/left01.jpg"), Path("l/left02.jpg"), Path("l/left10.jpg")]
    right = [Path("r/right10.jpg"), Path("r/right01.jpg"), Path("r/right02.jpg")]
    assert pair_files(left, right) == [(left[0], right[1]), (left[1], right[2]), (left[2], right[0])]
    with pytest.raises(InputError, match="left10.jpg"):
        pair_files(left, right[1:])
    assert pair_files([Path("a.png"), Path("b.png")], [Path("c.png"), Path("d.png")])[1] == (Path("b.png"),
                                                                                            Path("d.png"))


def test_synthetic_rig_recovers_baseline(tmp_path):
    board, cam = Board(9, 6, 25.0), true_camera()
    right_from_left = np.eye(4)
    right_from_left[:3, :3] = cv2.Rodrigues(np.radians([0.5, -1.0, 0.3]))[0]
    right_from_left[:3, 3] = [-50.0, 0.4, 0.2]  # a D435-like 50 mm baseline
    rng = np.random.default_rng(11)
    n = 0
    for pose in random_board_poses(board, cam, 30, rng=rng, fill=(0.3, 0.55)):
        right_pose = right_from_left @ pose
        uv = project_corners(board, cam, right_pose)
        if not np.all((uv > 40) & (uv < np.array(cam.size) - 40)):
            continue
        for side, p in (("left", pose), ("right", right_pose)):
            view = render_board(board, cam, p, blur_sigma_px=0.7, noise_sigma=1.5, supersample=2, rng=rng)
            cv2.imwrite(str(tmp_path / f"{side}{n:02d}.png"), view.image)
        n += 1
        if n == 8:
            break
    assert n >= 6
    result = calibrate_stereo(str(tmp_path / "left*.png"), str(tmp_path / "right*.png"), board, progress=False)
    assert len(result.pairs) >= 6
    np.testing.assert_allclose(result.translation_right_from_left_mm, right_from_left[:3, 3], atol=1.0)
    assert result.baseline_mm == pytest.approx(50.0, abs=0.5)
    assert np.degrees(np.linalg.norm(cv2.Rodrigues(result.rotation_right_from_left @ right_from_left[:3, :3].T)[0])) < 0.3
    assert result.epipolar_rms_px < 0.2
    maps = result.rectification.maps(result.left, result.right)
    assert maps["left_x"].shape == (480, 640) and maps["left_x"].dtype == np.float32


def test_opencv_stereo_sample():
    """intrinsics.yml (OpenCV's stereo sample: joint, same focal, fixed aspect, zero tangent, k1 k2 only)."""
    data = need_real_data()
    result = calibrate_stereo(str(data / "left*.jpg"), str(data / "right*.jpg"), Board(9, 6, 1.0), joint=True,
                              same_focal=True, model=ModelOptions(dist_model="k1k2", fix_aspect=True,
                                                                  zero_tangent=True), progress=False)
    published_m1 = np.array([[534.8033, 0, 335.6864], [0, 534.8033, 240.6618], [0, 0, 1]])
    published_m2 = np.array([[534.8033, 0, 334.5574], [0, 534.8033, 242.0532], [0, 0, 1]])
    assert np.abs(result.left.camera_matrix - published_m1).max() < 2.0
    assert np.abs(result.right.camera_matrix - published_m2).max() < 2.0
    assert result.baseline_mm == pytest.approx(3.33, abs=0.05)  # in board squares
    assert result.epipolar_rms_px < 0.5
