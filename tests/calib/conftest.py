"""Shared synthetic scenes for the calibration tests: a camera with known intrinsics and distortion, and rendered
checkerboard views of it written as image files (small, so the whole area's tests stay well under 90 s)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from cropline.calib.board import Board
from cropline.calib.synthetic import random_board_poses, render_board
from cropline.geometry.intrinsics import CameraIntrinsics

REAL_CALIB = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "calib" / "opencv"


def true_camera() -> CameraIntrinsics:
    """A 640×480 camera with OpenCV-sample-like barrel distortion."""
    return CameraIntrinsics.from_pinhole(536.0, 533.0, 342.0, 236.0, 640, 480, (-0.27, 0.06, 0.001, -0.0005, 0.0))


@pytest.fixture(scope="session")
def board() -> Board:
    return Board(9, 6, 25.0)


@pytest.fixture(scope="session")
def rendered_views(board):
    """Eight rendered views with blur and noise, and their truth."""
    rng = np.random.default_rng(7)
    cam = true_camera()
    poses = random_board_poses(board, cam, 8, rng=rng)
    return [render_board(board, cam, p, blur_sigma_px=0.8, noise_sigma=2.0, supersample=3, rng=rng) for p in poses]


@pytest.fixture(scope="session")
def board_folder(tmp_path_factory, rendered_views) -> Path:
    """The rendered views as PNG files in one folder."""
    folder = tmp_path_factory.mktemp("boards")
    for i, view in enumerate(rendered_views):
        cv2.imwrite(str(folder / f"view{i:02d}.png"), view.image)
    return folder


def need_real_data() -> Path:
    if not (REAL_CALIB / "left01.jpg").is_file():
        pytest.skip(f"real calibration images not found at {REAL_CALIB} (../shared/data/calib/opencv)")
    return REAL_CALIB
