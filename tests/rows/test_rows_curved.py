"""Curved rows: the synthetic field's exact truth, the curve fit and its model choice, the offset along the curve."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.geometry.frames import offset_from_field_pose
from cropline.offset.measure import measure_offset
from cropline.rows.fit import RowCurveTractor, RowFitConfig, fit_rows
from cropline.synth.curves import RowShape, offsets_along_curve, world_poses

CAMERA = "calibration/d435_paper.yaml"


def _points(kappa_1pm: float, rng: np.random.Generator, *, offset_mm: float = 30.0, slope: float = 0.01,
            y_range: tuple[float, float] = (1500.0, 12000.0), weeds: int = 20) -> np.ndarray:
    """Plant points on five parallel rows ``X = −offset + k·600 + slope·Y + ½κY²`` with jitter, gaps and weeds."""
    ys = np.arange(*y_range, 300.0)
    k = np.repeat(np.arange(-2, 3), len(ys))
    y = np.tile(ys, 5) + rng.normal(0, 30, len(k))
    x = -offset_mm + 600.0 * k + slope * y + 0.5 * kappa_1pm / 1000.0 * y**2 + rng.normal(0, 12, len(k))
    keep = rng.random(len(x)) > 0.1
    wx, wy = rng.uniform(-1500, 1500, weeds), rng.uniform(*y_range, weeds)
    return np.column_stack((np.r_[x[keep], wx], np.r_[y[keep], wy]))


# --- the synthetic field's curves and truth -------------------------------------------------------------------

@pytest.mark.parametrize("shape", [RowShape("arc", radius_m=200.0), RowShape("arc", radius_m=-500.0),
                                   RowShape("s_curve", amplitude_mm=300.0, wavelength_m=60.0)])
def test_row_shape_derivatives(shape: RowShape) -> None:
    y = np.linspace(-5000.0, 30000.0, 50)
    h = 1.0
    np.testing.assert_allclose(shape.c(y, 1), (shape.c(y + h) - shape.c(y - h)) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(shape.c(y, 2), (shape.c(y + h, 1) - shape.c(y - h, 1)) / (2 * h), atol=1e-9)
    if shape.kind == "arc":
        np.testing.assert_allclose(shape.curvature_per_mm(y), 1.0 / (shape.radius_m * 1000.0), rtol=1e-9)


def test_straight_truth_is_the_geometry_answer() -> None:
    lat, head, y = np.array([40.0, -25.0]), np.array([1.5, -3.0]), np.array([0.0, 5000.0])
    off, h, k = offsets_along_curve(RowShape(), lat, y, head, (100.0, -1500.0))
    expected = [offset_from_field_pose(a, b, (100.0, -1500.0)) for a, b in zip(lat, head, strict=True)]
    np.testing.assert_allclose(off, expected, atol=1e-9)
    np.testing.assert_allclose(h, head)
    np.testing.assert_allclose(k, 0.0)


@pytest.mark.parametrize("shape", [RowShape("arc", radius_m=200.0), RowShape("s_curve", amplitude_mm=300.0,
                                                                             wavelength_m=60.0)])
def test_curved_truth_is_on_the_row(shape: RowShape) -> None:
    """The truth's crossing point lies on the centre row, along the tractor's X axis through the implement."""
    y0, imp = 8000.0, (120.0, -1500.0)
    lat_w, head_w = world_poses(shape, [y0], [45.0], [2.0])
    off, head, kappa = offsets_along_curve(shape, lat_w, [y0], head_w, imp)
    psi = math.radians(head_w[0])
    # the implement in the world, moved by −offset along the tractor's X axis, is on the row
    px = lat_w[0] + imp[0] * math.cos(psi) + imp[1] * math.sin(psi) - off[0] * math.cos(psi)
    py = y0 - imp[0] * math.sin(psi) + imp[1] * math.cos(psi) + off[0] * math.sin(psi)
    assert px == pytest.approx(float(shape.c(py)), abs=1e-6)
    assert head[0] == pytest.approx(head_w[0] - math.degrees(math.atan(float(shape.c(py, 1)))), abs=1e-9)
    assert kappa[0] == pytest.approx(1000.0 * float(shape.curvature_per_mm(py)), rel=1e-9)


def test_rendered_plants_lie_on_the_truth_curve() -> None:
    """The renderer's centre-row plants, in the tractor frame, lie on a curve whose offset at the implement and
    curvature are the truth's (no jitter, flat scene: the geometry alone)."""
    from cropline.geometry import load_camera_file
    from cropline.synth.field import FieldScene, FieldSpec
    from cropline.synth.texture import TextureSpec

    shape = RowShape("arc", radius_m=200.0)
    spec = FieldSpec(seed=1, weeds_per_m2=0.0, row_shape=shape, jitter_across_mm=0.0, jitter_along_mm=0.0,
                     missing_rate=0.0, texture=TextureSpec(texel_mm=8.0), plant_range_mm=10_000.0)
    scene = FieldScene(spec, load_camera_file(CAMERA).model())
    y0 = 5000.0
    lat_w, head_w = world_poses(shape, [y0], [50.0], [1.0])
    frame = scene.render(float(lat_w[0]), y0, float(head_w[0]))
    p = frame.plants
    row = scene.layout.row_index[p.plant_id]
    xy = p.xy_tractor_mm[(row == 0) & (p.kind == 0)]
    c2, c1, c0 = np.polyfit(xy[:, 1], xy[:, 0], 2)
    off, _, kappa = offsets_along_curve(shape, lat_w, [y0], head_w, (0.0, 0.0))
    assert -c0 == pytest.approx(off[0], abs=0.5)
    assert 2000.0 * c2 == pytest.approx(kappa[0], rel=0.01)


# --- the fit ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kappa", [0.003, 0.005, -0.005])
def test_curve_recovered_and_chosen(kappa: float) -> None:
    errs, ks = [], []
    for seed in range(10):
        fit = fit_rows(_points(kappa, np.random.default_rng(seed)))
        assert fit.curved
        assert isinstance(fit.centre.line, RowCurveTractor)
        ks.append(fit.curvature_1pm)
        errs.append(-fit.centre.line.x_at(0.0) - 30.0)
        assert abs(fit.curvature_1pm - kappa) < 4 * fit.curvature_std_1pm
    assert np.mean(ks) == pytest.approx(kappa, abs=0.0005)
    assert np.sqrt(np.mean(np.square(errs))) < 8.0  # mm, 1.5 m behind the nearest plant


def test_straight_rows_keep_the_line() -> None:
    chosen = [fit_rows(_points(0.0, np.random.default_rng(seed))).curved for seed in range(30)]
    assert sum(chosen) <= 2  # the model choice is a test at a few per cent


def test_line_kept_when_the_view_is_too_short() -> None:
    fit = fit_rows(_points(0.005, np.random.default_rng(0), y_range=(1500.0, 3000.0)))
    assert not fit.curved and fit.centre is not None


def test_prior_from_earlier_frames_tips_a_weak_curve() -> None:
    """A gentle curve over a short view: the frame alone keeps the line, the tracker's prior tips it."""
    rng = np.random.default_rng(4)
    xy = _points(0.002, rng, y_range=(1500.0, 6500.0))
    alone = fit_rows(xy)
    assert not alone.curved
    assert math.isfinite(alone.curvature_data_1pm)  # its own estimate is still reported, for a tracker
    helped = fit_rows(xy, curvature_prior=(0.002, 0.0003))
    assert helped.curved and helped.curvature_1pm == pytest.approx(0.002, abs=0.0006)


def test_curved_rows_share_curvature_and_keep_spacing() -> None:
    fit = fit_rows(_points(0.005, np.random.default_rng(1)))
    x0 = {r.index: r.line.x0_mm for r in fit.rows}
    assert {r.line.curvature_per_mm for r in fit.rows} == {fit.rows[0].line.curvature_per_mm}
    for k in x0:
        assert x0[k] - x0[0] == pytest.approx(600.0 * k)


def test_fit_curvature_off_is_the_line_fit() -> None:
    xy = _points(0.005, np.random.default_rng(2))
    fit = fit_rows(xy, config=RowFitConfig(fit_curvature=False))
    assert not fit.curved and math.isnan(fit.curve_evidence)
    assert type(fit.centre.line).__name__ == "RowLineTractor"


# --- the offset along the curve --------------------------------------------------------------------------

def test_offset_along_the_curve_with_bounded_extrapolation() -> None:
    cfg = RowFitConfig(max_extrapolation_mm=2000.0)
    fit = fit_rows(_points(0.005, np.random.default_rng(3), offset_mm=30.0, slope=0.0), config=cfg)
    c = fit.centre
    near = c.y_min_mm
    m = measure_offset(fit, (0.0, near + 500.0), cfg)  # inside the plants: on the curve
    assert m.extrapolation_mm == 0.0 and m.curvature_1pm == pytest.approx(fit.curvature_1pm)
    assert m.offset_mm == pytest.approx(-float(c.line.x_at(near + 500.0)))
    m = measure_offset(fit, (0.0, near - 1500.0), cfg)  # within the bound: still the curve
    assert m.extrapolation_mm == pytest.approx(1500.0)
    assert m.offset_mm == pytest.approx(-float(c.line.x_at(near - 1500.0)))
    far = near - 6000.0  # beyond the bound: the tangent at 2 m before the nearest plant
    m = measure_offset(fit, (0.0, far), cfg)
    yb = near - 2000.0
    tangent = float(c.line.x_at(yb)) + c.line.slope_at(yb) * (far - yb)
    assert m.extrapolation_mm == pytest.approx(6000.0)
    assert m.offset_mm == pytest.approx(-tangent)
    assert m.heading_deg == pytest.approx(c.line.heading_deg_at(yb))


def test_rendered_curved_drive_end_to_end(tmp_path) -> None:
    """A short rendered drive on a 200 m bend (6 frames), end to end: exact truth written, the rows come out curved
    the right way, the curvature tracked."""
    from cropline.detect.classical import ClassicalDetector
    from cropline.offset.pipeline import OffsetPipeline, PipelineConfig
    from cropline.synth.drive import DriveSpec, render_drive
    from cropline.synth.field import FieldSpec
    from cropline.synth.texture import TextureSpec
    from cropline.synth.trajectory import TrajectorySpec

    spec = DriveSpec(speed_kmh=5.0, fps=3.0, duration_s=2.0, seed=3, noise_dn=1.0,
                     trajectory=TrajectorySpec(kinds=("constant",), initial_mm=40.0),
                     field=FieldSpec(seed=3, weeds_per_m2=0.5, row_shape=RowShape("arc", radius_m=200.0),
                                     texture=TextureSpec(texel_mm=6.0), plant_range_mm=12_000.0))
    result = render_drive(spec, CAMERA, tmp_path / "drive", progress=False, write_boxes=False)
    assert np.allclose(result.ground_truth.curvature_1pm, 5e-3)
    import cv2

    from cropline.geometry import load_camera_file

    pipe = OffsetPipeline(ClassicalDetector(), load_camera_file(CAMERA).model(), PipelineConfig(speed_mps=5 / 3.6))
    errs, kappas = [], []
    cap = cv2.VideoCapture(str(result.video_path))
    for i in range(len(result.poses)):
        ok, image = cap.read()
        assert ok
        r = pipe.process(image, i / 3.0, i)
        if r.measurement is not None:
            errs.append(r.measurement.offset_mm - result.ground_truth.offset_mm[i])
            kappas.append(r.fit.curvature_data_1pm)
    cap.release()
    assert len(errs) >= 5
    assert np.nanmean(kappas) > 0.0  # bends right, as drawn (one frame's estimate is noisy: ±0.004 /m)
    assert r.output.curvature_1pm > 0.001  # the tracker's, after a few frames
    # six frames are too few for the tracker to pin a 200 m bend (a frame alone: ±0.004 /m): the plumbing, not
    # the accuracy, is checked here (benchmarks/rows_curved.py measures that on 30-frame drives)
    assert np.sqrt(np.mean(np.square(errs))) < 45.0
