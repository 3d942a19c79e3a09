"""Board parsing, corner detection accuracy and the canonical corner order, on rendered boards with known corners."""

from __future__ import annotations

import numpy as np
import pytest

from cropline.calib.board import Board, parse_board, parse_length_mm
from cropline.calib.corners import DetectorOptions, canonical_order, detect_board
from cropline.errors import InputError


def test_parse_board_and_lengths():
    assert parse_board("9x6", square_mm=25).pattern_size == (9, 6)
    assert parse_board(" 7 X 4 ").n_corners == 28
    for bad in ("9", "9x", "axb", "1x6"):
        with pytest.raises(InputError):
            parse_board(bad)
    assert parse_length_mm("25mm") == 25.0
    assert parse_length_mm("2.5cm") == 25.0
    assert parse_length_mm("0.025m") == 25.0
    assert parse_length_mm("1in") == 25.4
    assert parse_length_mm("30") == 30.0
    for bad in ("25 furlongs", "-3mm", "0"):
        with pytest.raises(InputError):
            parse_length_mm(bad)


def test_object_points_and_colours():
    b = Board(9, 6, 25.0)
    pts = b.object_points_mm()
    assert pts.shape == (54, 3)
    np.testing.assert_allclose(pts[1], [25, 0, 0])
    np.testing.assert_allclose(pts[9], [0, 25, 0])
    assert b.orientation_unique and not Board(8, 6).orientation_unique
    # outer square at the origin is black, the one at the far end of X (cols odd) white
    assert b.is_black(np.array([-0.5]), np.array([-0.5]))[0]
    assert not b.is_black(np.array([8.5]), np.array([-0.5]))[0]


@pytest.mark.parametrize("method", ["classic", "sb"])
def test_detection_matches_truth_in_canonical_order(rendered_views, board, method):
    errors = []
    for view in rendered_views:
        found = detect_board(view.image, board, DetectorOptions(method=method))
        assert found is not None, "board not found in a rendered view"
        errors.append(np.linalg.norm(found.corners_uv_px - view.corners_uv_px, axis=1))  # index-wise: same order
    err = np.concatenate(errors)
    assert np.sqrt(np.mean(err**2)) < 0.1
    assert err.max() < 0.5


def test_canonical_order_undoes_every_detector_order(rendered_views, board):
    view = rendered_views[0]
    g = view.corners_uv_px.reshape(board.rows, board.cols, 2)
    for shuffled in (g, g[:, ::-1], g[::-1], g[::-1, ::-1]):
        out = canonical_order(shuffled.reshape(-1, 2), view.image, board)
        np.testing.assert_allclose(out, view.corners_uv_px)


def test_blank_image_has_no_board(board):
    assert detect_board(np.full((240, 320), 128, np.uint8), board) is None
