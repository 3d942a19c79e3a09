"""Zhang calibration against known answers: synthetic boards (exact truth) and OpenCV's published sample result."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import need_real_data, true_camera

from cropline.calib.board import Board
from cropline.calib.corners import BoardView, DetectionResult, DetectorOptions, RejectedView, detect_views
from cropline.calib.images import GreyImage
from cropline.calib.intrinsics import (
    ModelOptions,
    OutlierOptions,
    calibrate_from_files,
    calibrate_intrinsics,
    coverage_of,
)
from cropline.calib.outputs import write_intrinsics_outputs
from cropline.calib.synthetic import project_corners, random_board_poses
from cropline.calib.verdict import VerdictThresholds, judge
from cropline.errors import InputError
from cropline.fileio import MARKER


def _noisy_detection(n_views: int, noise_px: float, seed: int = 0, max_tilt_deg: float = 45.0) -> DetectionResult:
    """True corners of ``n_views`` random poses plus Gaussian noise per axis (no rendering: the calibration alone)."""
    board, cam = Board(9, 6, 25.0), true_camera()
    rng = np.random.default_rng(seed)
    views = []
    for i, pose in enumerate(random_board_poses(board, cam, n_views, rng=rng, max_tilt_deg=max_tilt_deg)):
        uv = project_corners(board, cam, pose) + rng.normal(0, noise_px, (board.n_corners, 2))
        views.append(BoardView(f"synthetic{i:02d}", uv, "classic", 2.5, 11))
    return DetectionResult(tuple(views), (), cam.size, board)


def test_twenty_views_with_0p2px_noise_recover_the_truth():
    """20 views, 0.2 px noise per axis, boards tilted up to 60°, over 10 random view sets.

    One set's error is random: measured over 20 sets, fx is within 0.3 % in 95 % of them at 60° tilt (65 % at
    45°), so the claim checked is the RMS over sets, plus that each error is within 4 reported deviations.
    """
    truth = true_camera()
    fx, fy, k1 = [], [], []
    for seed in range(10):
        result = calibrate_intrinsics(_noisy_detection(20, 0.2, seed=seed, max_tilt_deg=60.0))
        k = result.intrinsics
        fx.append(k.fx / truth.fx - 1)
        fy.append(k.fy / truth.fy - 1)
        k1.append(k.dist_coeffs[0] - truth.dist_coeffs[0])
        assert abs(k.fx - truth.fx) < 4 * result.std.fx and abs(k.fy - truth.fy) < 4 * result.std.fy
        assert abs(k1[-1]) < 4 * result.std.dist[0]
        assert abs(k.cx - truth.cx) < 4 * result.std.cx and abs(k.cy - truth.cy) < 4 * result.std.cy
        # OpenCV's RMS is over 2-D distances: sqrt(2) x the per-axis noise, a little less for the fitted dof
        assert result.rms_px == pytest.approx(0.2 * np.sqrt(2), abs=0.03)
        assert not result.rejected
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    assert rms(fx) < 0.003 and rms(fy) < 0.003
    assert rms(k1) < 0.01


def test_rendered_images_through_the_whole_pipeline(rendered_views, board):
    truth = true_camera()
    images = [GreyImage(f"r{i}", v.image) for i, v in enumerate(rendered_views)]
    detection = detect_views(images, board, progress=False)
    assert len(detection.views) == len(rendered_views)
    result = calibrate_intrinsics(detection)
    assert abs(result.intrinsics.fx / truth.fx - 1) < 0.003
    assert abs(result.intrinsics.dist_coeffs[0] - truth.dist_coeffs[0]) < 0.01
    assert result.rms_px < 0.15


def test_a_corrupted_view_is_rejected_as_outlier():
    clean = _noisy_detection(12, 0.1, seed=1)
    rng = np.random.default_rng(5)
    views = list(clean.views)
    bad = views[4]
    views[4] = BoardView(bad.name, bad.corners_uv_px + rng.normal(0, 2.0, bad.corners_uv_px.shape), "classic", 2.5, 11)
    detection = DetectionResult(tuple(views), (), clean.image_size, clean.board)
    kept = calibrate_intrinsics(detection, outliers=OutlierOptions(enabled=False))
    result = calibrate_intrinsics(detection)
    assert [r.name for r in result.rejected] == [bad.name]
    assert "outlier" in result.rejected[0].reason
    assert result.rms_px < 0.15 < kept.rms_px
    assert abs(result.intrinsics.fx - true_camera().fx) < abs(kept.intrinsics.fx - true_camera().fx) + 0.5


def test_fewer_than_three_views_is_an_error_naming_the_files():
    two = _noisy_detection(2, 0.1)
    detection = DetectionResult(two.views, (RejectedView("shots/blank.png", "no 9x6 board found"),),
                                two.image_size, two.board)
    with pytest.raises(InputError) as err:
        calibrate_intrinsics(detection)
    assert "only 2 usable view" in str(err.value) and "blank.png (no 9x6 board found)" in str(err.value)


def test_coverage_known_answer():
    cov = coverage_of(np.array([[10.0, 10.0], [630.0, 470.0], [12.0, 11.0]]), (640, 480))
    assert cov.counts.shape == (6, 8)
    assert cov.counts[0, 0] == 2 and cov.counts[5, 7] == 1
    assert cov.fraction == pytest.approx(2 / 48)


def test_verdict_levels_follow_thresholds():
    result = calibrate_intrinsics(_noisy_detection(20, 0.2))
    assert judge(result).level == "good"
    assert judge(result, VerdictThresholds(rms_good_px=0.1)).level == "acceptable"
    strict = judge(result, VerdictThresholds(rms_good_px=0.05, rms_redo_px=0.1))
    assert strict.level == "redo" and not strict.ok and "RMS" in strict.line()
    few = judge(result, VerdictThresholds(views_good=30))
    assert few.level == "acceptable" and any("at least 30" in tip for tip in few.advice)  # says what to do


def test_redo_writes_report_but_no_camera_file(tmp_path, board_folder):
    result = calibrate_from_files([board_folder], Board(9, 6, 25.0), progress=False)
    redo = judge(result, VerdictThresholds(rms_good_px=0.001, rms_redo_px=0.002))
    written = write_intrinsics_outputs(result, redo, tmp_path / "out")
    assert not written.camera_written
    assert sorted(p.name for p in (tmp_path / "out").iterdir() if p.name != MARKER) == ["report.png", "views.csv"]


def test_opencv_sample_reproduced_with_its_settings():
    """OpenCV's published left_intrinsics.yml: cornerSubPix 11 px half-window, fixed aspect, all 13 views."""
    data = need_real_data()
    result = calibrate_from_files(sorted(data.glob("left*.jpg")), Board(9, 6, 25.0),
                                  detector=DetectorOptions(method="classic", subpix_half_window_px=11),
                                  model=ModelOptions(fix_aspect=True), outliers=OutlierOptions(enabled=False),
                                  progress=False)
    k = result.intrinsics
    assert len(result.views) == 13
    assert abs(k.fx - 535.9157) < 0.5 and abs(k.fy - 535.9157) < 0.5
    assert abs(k.cx - 342.2832) < 0.5 and abs(k.cy - 235.5708) < 0.5
    assert abs(result.rms_px - 0.39259) < 0.01
    np.testing.assert_allclose(k.dist_coeffs[:2], [-0.26637, -0.03859], atol=0.01)


def test_opencv_sample_with_default_settings_has_no_outlier_view():
    """The adaptive window fixes left02's 1.18 px error (the 11 px window reaches its neighbours there)."""
    data = need_real_data()
    result = calibrate_from_files(sorted(data.glob("left*.jpg")), Board(9, 6, 25.0),
                                  model=ModelOptions(fix_aspect=True), progress=False)
    assert len(result.views) == 13 and not result.rejected
    assert result.rms_px < 0.25
    assert result.per_view_rms_px.max() < 0.3
    assert abs(result.intrinsics.fx - 535.9157) < 4  # within a few of the published value's 0.9 px sigma
    assert judge(result).level == "good"
