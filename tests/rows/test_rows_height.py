"""The plant point's height from the rows: exact re-projection, recovery from flat to tall plants, smoothing."""

from __future__ import annotations

import numpy as np
import pytest

from cropline.geometry.camera import CameraModel
from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.geometry.mount import CameraMount
from cropline.rows.fit import fit_rows
from cropline.rows.height import HeightEstimate, HeightTracker, estimate_point_height, shift_points_to_height


def _model(roll: float = 0.0, yaw: float = 0.0) -> CameraModel:
    intr = CameraIntrinsics.from_pinhole(421.5, 411.5, 332.5, 249.9, 640, 480)
    return CameraModel(intr, CameraMount(height_mm=2500.0, pitch_deg=30.0, roll_deg=roll, yaw_deg=yaw))


def _plant_pixels(model: CameraModel, height_mm: float, rng: np.random.Generator, *, offset_mm: float = 40.0,
                  kappa_1pm: float = 0.0, noise_px: float = 0.4) -> np.ndarray:
    """Pixels of plant points at ``height_mm`` on five rows (600 mm apart), seen by ``model``."""
    ys = np.arange(1800.0, 9000.0, 300.0)
    pts = []
    for k in range(-2, 3):
        y = ys + rng.normal(0, 20, len(ys))
        x = -offset_mm + 600.0 * k + 0.5 * kappa_1pm / 1000.0 * y**2 + rng.normal(0, 8, len(ys))
        pts.append(np.column_stack((x, y, np.full(len(ys), height_mm))))
    uv = model.tractor_to_pixel(np.vstack(pts))
    uv = uv + rng.normal(0, noise_px, uv.shape)
    w, h = model.intrinsics.size
    ok = np.isfinite(uv[:, 0]) & (uv[:, 0] > 0) & (uv[:, 0] < w) & (uv[:, 1] > 0) & (uv[:, 1] < h)
    return uv[ok]


def test_shift_points_to_height_is_the_same_ray() -> None:
    model = _model(roll=1.0, yaw=-1.5)
    uv = np.array([[100.0, 400.0], [320.0, 300.0], [600.0, 260.0]])
    p60 = model.pixel_to_plane(uv, 60.0)
    p200 = model.pixel_to_plane(uv, 200.0)
    cam = model.mount.position_tractor_mm
    np.testing.assert_allclose(shift_points_to_height(p60, 60.0, 200.0, cam), p200, atol=1e-6)
    np.testing.assert_allclose(shift_points_to_height(p200, 200.0, 0.0, cam), model.pixel_to_ground(uv), atol=1e-6)


@pytest.mark.parametrize("true_h", [0.0, 60.0, 150.0, 300.0])
@pytest.mark.parametrize("kappa", [0.0, 0.004])
def test_height_recovered_from_flat_to_tall(true_h: float, kappa: float) -> None:
    """Points projected at a wrong height (100 mm) give back the true one, straight or curved rows."""
    model = _model(roll=1.0, yaw=-1.5)
    cam = model.mount.position_tractor_mm
    errs = []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        uv = _plant_pixels(model, true_h, rng, kappa_1pm=kappa)
        xy = model.pixel_to_plane(uv, 100.0)
        fit = fit_rows(xy, curvature_prior=(kappa, 1e-4) if kappa else None)
        est = estimate_point_height(xy, np.ones(len(xy)), fit, 600.0, 100.0, cam)
        assert est is not None
        errs.append(est.height_mm - true_h)
        assert abs(est.height_mm - true_h) < 4 * est.std_mm + 5.0
    assert abs(np.mean(errs)) < 8.0


def test_height_fixes_the_offset_bias() -> None:
    """A wrong height biases the offset in proportion to it; re-projecting at the estimate removes the bias."""
    model = _model()
    cam = model.mount.position_tractor_mm
    rng = np.random.default_rng(3)
    uv = _plant_pixels(model, 250.0, rng, offset_mm=150.0, noise_px=0.1)
    xy = model.pixel_to_plane(uv, 0.0)
    wrong = fit_rows(xy)
    est = estimate_point_height(xy, np.ones(len(xy)), wrong, 600.0, 0.0, cam)
    fixed = fit_rows(shift_points_to_height(xy, 0.0, est.height_mm, cam))
    err_wrong = abs(-wrong.centre.line.x_at(0.0) - 150.0)
    err_fixed = abs(-fixed.centre.line.x_at(0.0) - 150.0)
    assert err_wrong > 10.0  # 250 mm of height at 150 mm offset: ~15 mm
    assert err_fixed < 3.0


def test_no_estimate_from_a_single_row() -> None:
    model = _model()
    rng = np.random.default_rng(0)
    uv = _plant_pixels(model, 100.0, rng)
    xy = model.pixel_to_plane(uv, 100.0)
    one = np.abs(xy[:, 0] + 40.0) < 200.0
    fit = fit_rows(xy[one])
    assert estimate_point_height(xy[one], np.ones(int(one.sum())), fit, 600.0, 100.0,
                                 model.mount.position_tractor_mm) is None


def test_tracker_smooths_and_ignores_weak_estimates() -> None:
    tr = HeightTracker(60.0, initial_std_mm=50.0, walk_mm_per_frame=0.5)
    rng = np.random.default_rng(0)
    for _ in range(100):
        tr.update(HeightEstimate(200.0 + rng.normal(0, 20), 20.0, 80))
    assert tr.height_mm == pytest.approx(200.0, abs=6.0)
    before = tr.height_mm
    tr.update(HeightEstimate(5000.0, 500.0, 10))  # too uncertain: ignored
    tr.update(None)
    assert tr.height_mm == pytest.approx(before)
