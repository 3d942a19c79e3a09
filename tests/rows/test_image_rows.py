"""Image-space rows on rendered perspective rows with known ``c(v)`` and ``d(v)``, and on real images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from cropline.errors import InputError
from cropline.rows.image_rows import ImageRowDetector, ImageRows

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def render(c_of_v, d_of_v, *, h=240, w=320, v_top=30, width_frac=0.18, missing=0.0, seed=0, weeds=0) -> np.ndarray:
    """Float mask ``(h, w)`` of rows ``u = c(v) + k·d(v)`` (pixel coverage), from ``v_top`` to the bottom.

    ``missing``: fraction of 12-px stretches of each row left out (missing plants); ``weeds``: random blobs.
    """
    rng = np.random.default_rng(seed)
    v = np.arange(v_top, h) + 0.5
    c, d = c_of_v(v), d_of_v(v)
    x = np.arange(w, dtype=np.float64)
    mask = np.zeros((h, w))
    stretch = np.arange(len(v)) // 12
    for k in range(-30, 31):
        centre = c + k * d
        half = width_frac * d / 2
        cover = np.clip(np.minimum(x[None, :] + 1, (centre + half)[:, None])
                        - np.maximum(x[None, :], (centre - half)[:, None]), 0, 1)
        cover[(rng.random(stretch[-1] + 1) < missing)[stretch]] = 0
        mask[v_top:] = np.maximum(mask[v_top:], cover)
    for _ in range(weeds):
        cv2.circle(mask, (int(rng.integers(0, w)), int(rng.integers(v_top, h))), int(rng.integers(2, 6)), 1.0, -1)
    return mask


def straight_rows(u_vp=150.0, v_h=-40.0, slope=0.4, spacing_per_px=0.35):
    """Rows through one vanishing point ``(u_vp, v_h)``: row 0 has du/dv = slope, spacing grows linearly."""
    return (lambda v: u_vp + slope * (v - v_h)), (lambda v: spacing_per_px * (v - v_h))


def pinhole_rows(curvature_1pm=0.0, *, focal_px=300.0, pitch_deg=25.0, height_m=1.2, spacing_m=0.45,
                 offset_m=0.1, slope=0.02, w=320, h=240):
    """``c(v)``, ``d(v)`` of ground rows ``X_k(Y) = offset + k·spacing + slope·Y + ½·κ·Y²`` (metres; parallel,
    one shared curvature ``κ``) seen by a pinhole camera without roll, pitched down, principal point at the image
    centre: each image row is inverted to its ground distance ``Y`` and the rows projected, independently of the
    detector's own derivation. Row 0 passes ``offset_m`` right of the camera."""
    pitch = np.radians(pitch_deg)
    u0, v0 = w / 2, h / 2

    def ground_y(v):
        return height_m * (focal_px * np.cos(pitch) - (v - v0) * np.sin(pitch)) / (
            (v - v0) * np.cos(pitch) + focal_px * np.sin(pitch))

    def u_of(k, v):
        y = ground_y(v)
        x = offset_m + k * spacing_m + slope * y + 0.5 * curvature_1pm * y * y
        return u0 + focal_px * x / (y * np.cos(pitch) + height_m * np.sin(pitch))

    return (lambda v: u_of(0, v)), (lambda v: u_of(1, v) - u_of(0, v))


def assert_rows_match(rows: ImageRows, c_of_v, d_of_v, v_from: int, *, tol_c_frac: float, tol_d_frac: float):
    v = np.arange(v_from, len(rows.center_u_px))
    vc = v + 0.5
    d_true = d_of_v(vc)
    # our row 0 may be any true row: compare modulo the spacing
    k = np.round((rows.center_u_px[v] - c_of_v(vc)) / d_true)
    assert np.ptp(k) == 0, "row 0 changed identity along the image"
    err_c = rows.center_u_px[v] - (c_of_v(vc) + k * d_true)
    assert np.abs(err_c / d_true).max() < tol_c_frac, np.abs(err_c / d_true).max()
    assert np.abs(rows.spacing_px[v] / d_true - 1).max() < tol_d_frac, np.abs(rows.spacing_px[v] / d_true - 1).max()


def test_straight_perspective_rows_and_their_vanishing_point():
    c, d = straight_rows()
    rows = ImageRowDetector(center_degree=1, spacing_degree=1)(render(c, d))
    assert rows is not None
    assert_rows_match(rows, c, d, 30, tol_c_frac=0.02, tol_d_frac=0.02)
    assert rows.horizon_v_px == pytest.approx(-40.0, abs=6.0)
    u_at_horizon = rows.center_u_px[0] + (rows.horizon_v_px - 0.5) * (rows.center_u_px[1] - rows.center_u_px[0])
    assert rows.vanishing_point_uv_px[0] == pytest.approx(u_at_horizon, abs=1e-6)
    assert rows.confidence > 0.8
    assert {-1, 0, 1} <= set(rows.k.tolist())


def test_vanishing_point_of_straight_rows_is_where_they_meet():
    c, d = straight_rows(u_vp=190.0, v_h=-30.0, slope=-0.2)
    rows = ImageRowDetector(center_degree=1, spacing_degree=1)(render(c, d))
    assert rows.vanishing_point_uv_px == pytest.approx([190.0, -30.0], abs=5.0)


def test_default_model_follows_curved_rows_with_weeds_and_missing_plants():
    def c(v):
        return 170.0 + 0.25 * (v + 40) - 40.0 * ((240.0 - v) / 240.0) ** 2

    def d(v):
        return 0.33 * (v + 40)

    mask = render(c, d, missing=0.2, weeds=60, seed=4) > 0.5
    rows = ImageRowDetector()(mask)
    assert rows is not None
    # CRBD's tolerance is a tenth of the spacing; ask for well inside it
    assert_rows_match(rows, c, d, 40, tol_c_frac=0.05, tol_d_frac=0.05)
    assert rows.confidence > 0.3


@pytest.mark.parametrize("curvature_1pm", [0.02, -0.01])
def test_curved_ground_rows_choose_the_curved_model_and_give_their_curvature(curvature_1pm):
    # a ground parabola through a pinhole is c(v) = α + β·s + γ/s (s = v − v_h): the model's curvature term
    c, d = pinhole_rows(curvature_1pm)
    for seed in range(2):
        mask = render(c, d, v_top=20, missing=0.15, weeds=30, seed=seed) > 0.5
        rows = ImageRowDetector()(mask)
        assert rows is not None and rows.curve_terms >= 1
        assert_rows_match(rows, c, d, 30, tol_c_frac=0.05, tol_d_frac=0.05)
        # 4.5 m ahead; the model with a changing curvature (curve_terms 2, which the criterion sometimes picks
        # here) pins it down less well at the ends of the view
        kappa = rows.ground_curvature_per_spacing(120, 300.0) / 0.45
        assert kappa == pytest.approx(curvature_1pm, rel=0.35), kappa
        # the parabola alone: one curvature all the way, 6 m and 1.6 m ahead
        parabola = ImageRowDetector(center_degree=2)(mask)
        assert parabola.curve_terms == 1
        for v in (100, 200):
            kappa = parabola.ground_curvature_per_spacing(v, 300.0) / 0.45
            assert kappa == pytest.approx(curvature_1pm, rel=0.15), (v, kappa)
        # the straight model alone does not follow the rows
        with pytest.raises(AssertionError):
            assert_rows_match(ImageRowDetector(center_degree=1)(mask), c, d, 30, tol_c_frac=0.05, tol_d_frac=0.05)


def test_straight_rows_choose_the_straight_model():
    c, d = pinhole_rows(0.0)
    for seed in range(3):
        rows = ImageRowDetector()(render(c, d, v_top=20, missing=0.15, weeds=30, seed=seed) > 0.5)
        assert rows.curve_terms == 0 and rows.ground_curvature_per_spacing(200, 300.0) == 0.0
        assert_rows_match(rows, c, d, 30, tol_c_frac=0.03, tol_d_frac=0.03)
    c, d = straight_rows()
    for seed in range(3):
        rows = ImageRowDetector()(render(c, d, missing=0.1, weeds=20, seed=seed))
        assert rows.curve_terms == 0, seed
        np.testing.assert_array_equal(rows.bend_px2[np.isfinite(rows.spacing_px)], 0.0)
    # no horizon, no ground curvature (a top-down view)
    top = ImageRowDetector()(render(lambda v: 150.0 + 0 * v, lambda v: 55.0 + 0 * v, v_top=0))
    assert np.isnan(top.ground_curvature_per_spacing(200, 300.0))


def test_tracking_takes_up_a_curve_that_comes_along():
    tracker = ImageRowDetector()
    paths, terms = [], []
    for i, kappa in enumerate([0.0] * 3 + [0.004 * j for j in range(1, 6)] + [0.02] * 4):
        c, d = pinhole_rows(kappa)
        rows = tracker(render(c, d, v_top=20, missing=0.1, weeds=20, seed=i) > 0.5)
        paths.append(tracker.last_path)
        terms.append(rows.curve_terms)
        assert_rows_match(rows, c, d, 30, tol_c_frac=0.06, tol_d_frac=0.06)
    assert terms[:3] == [0, 0, 0] and terms[-1] >= 1
    assert paths[0] == "cold" and set(paths[1:]) == {"warm"}  # the model grew while tracking
    assert rows.ground_curvature_per_spacing(200, 300.0) / 0.45 == pytest.approx(0.02, rel=0.3)


def test_row_zero_is_the_row_nearest_the_image_centre_at_the_bottom():
    c, d = straight_rows(u_vp=100.0, slope=0.1)
    rows = ImageRowDetector()(render(c, d))
    bottom = rows.u_px[-1]
    nearest = rows.k[np.nanargmin(np.abs(bottom - 160.0))]
    assert nearest == 0
    np.testing.assert_allclose(rows.adjacent_u_px(3)[:, 1], rows.center_u_px)
    np.testing.assert_allclose(rows.adjacent_u_px(3)[:, 2] - rows.adjacent_u_px(3)[:, 1], rows.spacing_px)


def test_parallel_rows_of_a_top_down_view():
    rows = ImageRowDetector(center_degree=1, spacing_degree=1)(render(lambda v: 150.0 + 0 * v, lambda v: 55.0 + 0 * v,
                                                                        v_top=0))
    assert rows is not None
    assert np.nanmax(np.abs(rows.spacing_px / 55.0 - 1)) < 0.02
    assert rows.horizon_v_px < -2000 or rows.horizon_v_px == float("inf")


def test_larger_images_are_reduced_and_answered_in_their_own_pixels():
    c, d = straight_rows()
    small = render(c, d)
    big = cv2.resize(small, (960, 720), interpolation=cv2.INTER_LINEAR)
    rows_small = ImageRowDetector()(small)
    rows_big = ImageRowDetector()(big)
    assert rows_big.u_px.shape[0] == 720 and rows_big.image_size_wh == (960, 720)
    v = np.arange(60, 240)
    np.testing.assert_allclose(rows_big.center_u_px[3 * v + 1] / 3, rows_small.center_u_px[v], atol=1.0)


def test_a_large_mask_is_fitted_as_its_area_resized_image():
    # the band profiles come from an integral image, not from a resize: the same numbers, for bool and float masks
    c, d = curved_rows()
    big = cv2.resize(render(c, d, missing=0.2, weeds=40, seed=3), (960, 720), interpolation=cv2.INTER_NEAREST)
    for mask in (big > 0.5, big.astype(np.float32)):
        small = cv2.resize(mask.astype(np.float32), (320, 240), interpolation=cv2.INTER_AREA)
        rows_big = ImageRowDetector()(mask, warm_start=False)
        rows_small = ImageRowDetector()(small, warm_start=False)
        v = np.arange(0, 240)
        np.testing.assert_allclose(rows_big.center_u_px[3 * v + 1] / 3, rows_small.center_u_px[v], atol=1e-3)
        np.testing.assert_allclose(rows_big.spacing_px[3 * v + 1] / 3, rows_small.spacing_px[v], atol=1e-3)


def row_points(c, d, *, step_v: float, seed: int, jitter: float = 0.02, missing: float = 0.1) -> np.ndarray:
    """Plant points ``(N, 2)`` on the rows ``u_k(v) = c(v) + k·d(v)`` of a 320 × 240 image, every ``step_v`` rows,
    ``jitter`` spacings off their row, a share ``missing`` left out."""
    rng = np.random.default_rng(seed)
    pts = []
    for v in np.arange(40, 240, step_v):
        for k in range(-4, 5):
            u = c(v) + k * d(v) + rng.normal(0, jitter * d(v))
            if 0 <= u < 320 and rng.random() >= missing:
                pts.append((u, v))
    return np.array(pts)


def test_rows_from_plant_points():
    c, d = straight_rows()
    rows = ImageRowDetector().from_points(row_points(c, d, step_v=6.0, seed=2), (320, 240), radius_px=3)
    assert rows is not None
    assert_rows_match(rows, c, d, 60, tol_c_frac=0.05, tol_d_frac=0.05)


def test_points_of_a_large_image_are_drawn_at_the_work_size_as_the_full_size_discs_reduce():
    """``from_points`` on an image wider than the work size draws its discs straight at the work size: the band
    profiles carry the full-size discs' mass (within 2 %) and shape (within 5 %), and the rows are the same as
    those of the full-size canvas fitted by the mask method."""
    from cropline.rows.image_rows import _work_disc_radius

    c, d = straight_rows()
    pts = row_points(c, d, step_v=5.0, seed=5) * (2.675, 2.0)  # an 856 × 480 image (a 320 × 179 work size)
    weights = np.random.default_rng(5).uniform(0.3, 1.0, len(pts))
    canvas = np.zeros((480, 856), np.float32)
    for (u, v), wt in zip(pts, weights, strict=True):
        cv2.circle(canvas, (int(u), int(v)), 9, float(wt), -1)
    det = ImageRowDetector()
    work = det._work_shape(480, 856)
    full = det._bands(canvas, work)
    scale = np.sqrt(work[0] / 480 * work[1] / 856)
    assert _work_disc_radius(9, round(float(scale), 6)) > 0
    rows_points = det.from_points(pts, (856, 480), weights=weights, radius_px=9, warm_start=False)
    rows_canvas = ImageRowDetector()(canvas, warm_start=False)
    # the same drawing, reduced by from_points' own rasteriser, through the band profiles
    small = np.zeros(work, np.uint8)
    r = _work_disc_radius(9, round(float(scale), 6))
    sx, sy = work[1] / 856, work[0] / 480
    for (u, v), wt in zip(pts, weights, strict=True):
        centre = (round(((int(u) + 0.5) * sx - 0.5) * 16), round(((int(v) + 0.5) * sy - 0.5) * 16))
        cv2.circle(small, centre, r, round(wt * 255), -1, cv2.LINE_AA, 4)
    drawn = det._bands(small.astype(np.float32) / 255, work)
    assert abs(drawn.mass.sum() / full.mass.sum() - 1) < 0.02
    assert np.linalg.norm(drawn.smooth - full.smooth) < 0.05 * np.linalg.norm(full.smooth)
    assert rows_points is not None and rows_canvas is not None
    v = np.arange(120, 480)
    np.testing.assert_allclose(rows_points.center_u_px[v], rows_canvas.center_u_px[v], atol=2.0)
    np.testing.assert_allclose(rows_points.spacing_px[v], rows_canvas.spacing_px[v], rtol=0.01)
    assert_rows_match(rows_points, lambda vv: 2.675 * c(vv / 2.0), lambda vv: 2.675 * d(vv / 2.0), 120,
                      tol_c_frac=0.05, tol_d_frac=0.05)


def test_points_far_off_the_image_and_absurd_radii_draw_nothing_harmful():
    c, d = straight_rows()
    pts = row_points(c, d, step_v=5.0, seed=0, jitter=0.0, missing=0.0) * (2.675, 2.0)
    hostile = np.vstack([pts, [[1e30, -1e30], [np.nan, 5.0], [-1e300, 1e300]]])
    weights = np.r_[np.ones(len(pts)), 1.0, 1.0, np.nan]
    for size in ((856, 480), (320, 240)):
        scale = np.array(size) / (856, 480)
        clean = ImageRowDetector().from_points(pts * scale, size, warm_start=False)
        messy = ImageRowDetector().from_points(hostile * scale, size, weights=weights, warm_start=False)
        assert clean is not None and messy is not None
        np.testing.assert_allclose(messy.center_u_px, clean.center_u_px, atol=1e-9)
        assert ImageRowDetector().from_points(pts * scale, size, radius_px=1e9, warm_start=False) is None


def test_no_rows_means_none_or_no_confidence():
    assert ImageRowDetector()(np.zeros((240, 320), bool)) is None
    assert ImageRowDetector()(np.ones((240, 320), bool)) is None
    rng = np.random.default_rng(0)
    rows = ImageRowDetector()(rng.random((240, 320)) < 0.1)  # speckle without rows
    assert rows is None or rows.confidence < 0.15


def test_bad_arguments():
    with pytest.raises(InputError, match="2-D vegetation mask"):
        ImageRowDetector()(np.zeros((240, 320, 3)))
    with pytest.raises(InputError, match="center_degree"):
        ImageRowDetector(center_degree=7)
    c, d = straight_rows()
    rows = ImageRowDetector()(render(c, d))
    with pytest.raises(ValueError, match="odd"):
        rows.adjacent_u_px(2)


def curved_rows(shift=0.0, bend=40.0, spacing_per_px=0.33):
    """The curved rows of the default-model test, moved sideways by ``shift`` px."""
    def c(v):
        return 170.0 + shift + 0.25 * (v + 40) - bend * ((240.0 - v) / 240.0) ** 2

    def d(v):
        return spacing_per_px * (v + 40)

    return c, d


def assert_same_rows(a: ImageRows, b: ImageRows, v_from: int, *, tol_frac: float):
    """Two fits describe the same rows (row 0 may be a different row): centre modulo the spacing, and spacing."""
    v = np.arange(v_from, len(a.center_u_px))
    d = b.spacing_px[v]
    step = a.center_u_px[v] - b.center_u_px[v]
    step = step - np.round(step / d) * d
    assert np.abs(step / d).max() < tol_frac, np.abs(step / d).max()
    assert np.abs(a.spacing_px[v] / d - 1).max() < tol_frac, np.abs(a.spacing_px[v] / d - 1).max()


def test_tracked_fit_of_a_moving_sequence_equals_the_cold_fit_of_each_frame():
    tracker, cold = ImageRowDetector(), ImageRowDetector()
    paths = []
    for i in range(10):  # rows drift 1.5 px a frame, bend and spacing change a little: a camera on a tractor
        c, d = curved_rows(shift=1.5 * i, bend=40.0 + i, spacing_per_px=0.33 * (1 + 0.004 * i))
        mask = render(c, d, missing=0.15, weeds=30, seed=i) > 0.5
        tracked = tracker(mask)
        paths.append(tracker.last_path)
        single = cold(mask, warm_start=False)
        assert tracked is not None and single is not None
        assert_same_rows(tracked, single, 40, tol_frac=0.03)
        assert_rows_match(tracked, c, d, 40, tol_c_frac=0.05, tol_d_frac=0.05)
        assert abs(tracked.confidence - single.confidence) < 0.1
    assert paths[0] == "cold" and paths[1:] == ["warm"] * 9  # no needless re-acquisition
    assert cold.last_path is None  # warm_start=False neither reads nor writes the remembered fit


def test_tracking_reacquires_after_a_jump():
    tracker = ImageRowDetector()
    c, d = straight_rows()
    for i in range(3):
        tracker(render(c, d, seed=i))
    assert tracker.last_path == "warm"
    # a cut: other rows, 1.6× closer to the camera, half a spacing sideways
    c2, d2 = straight_rows(u_vp=170.0, v_h=-60.0, slope=-0.3, spacing_per_px=0.56)
    mask = render(lambda v: c2(v) + 0.5 * d2(v), d2, seed=7)
    rows = tracker(mask)
    assert tracker.last_path == "reacquired"
    assert_rows_match(rows, lambda v: c2(v) + 0.5 * d2(v), d2, 30, tol_c_frac=0.05, tol_d_frac=0.05)
    # the full search, as a fresh detector's; polished by Newton steps instead of BFGS (the same objective)
    fresh = ImageRowDetector()(mask)
    np.testing.assert_allclose(rows.center_u_px, fresh.center_u_px, atol=0.5)
    np.testing.assert_allclose(rows.spacing_px, fresh.spacing_px, rtol=0.01)
    tracker(render(lambda v: c2(v) + 0.5 * d2(v) + 1.0, d2, seed=8))
    assert tracker.last_path == "warm"  # and tracks the new rows from there


def test_tracking_does_not_stay_on_a_harmonic_when_every_other_row_goes():
    tracker = ImageRowDetector()
    c, d = straight_rows(spacing_per_px=0.3)
    for i in range(3):
        tracker(render(c, d, seed=i))
    d2 = lambda v: 2 * d(v)  # noqa: E731 - every other row is gone: the rows are twice as far apart
    rows = tracker(render(c, d2, width_frac=0.09, seed=5))
    assert tracker.last_path == "reacquired"
    assert_rows_match(rows, c, d2, 60, tol_c_frac=0.05, tol_d_frac=0.05)


def test_lost_rows_then_found_again_and_other_image_sizes():
    tracker = ImageRowDetector()
    c, d = straight_rows()
    tracker(render(c, d))
    assert tracker(np.zeros((240, 320), bool)) is None  # rows lost: nothing to track
    rows = tracker(render(c, d, seed=1))
    assert tracker.last_path == "cold" and rows is not None
    assert_rows_match(rows, c, d, 30, tol_c_frac=0.02, tol_d_frac=0.02)
    big = cv2.resize(render(c, d, seed=2), (640, 480), interpolation=cv2.INTER_LINEAR)
    assert tracker(big) is not None and tracker.last_path == "cold"  # another size: another video
    tracker.reset()
    tracker(big)
    assert tracker.last_path == "cold"


def test_from_points_tracks_too():
    c, d = straight_rows()
    rng = np.random.default_rng(3)
    tracker = ImageRowDetector()
    for i in range(3):
        pts = [(c(v) + k * d(v) + i + rng.normal(0, 0.02 * d(v)), v) for v in np.arange(40, 240, 6.0)
               for k in range(-4, 5) if 0 <= c(v) + k * d(v) + i < 320]
        rows = tracker.from_points(np.array(pts), (320, 240), radius_px=3)
        assert_rows_match(rows, lambda v, i=i: c(v) + i, d, 60, tol_c_frac=0.05, tol_d_frac=0.05)
    assert tracker.last_path == "warm"


CRBD = DATA / "crbd"


@pytest.mark.skipif(not (CRBD / "gt").is_dir(), reason=f"real CRBD data not found at {CRBD}")
def test_real_crbd_straight_rows_beat_tmgem():
    from cropline.eval.crbd import detect_crbd_rows, list_crbd
    from cropline.eval.crda import crda, read_crp, read_tmg

    items = [it for it in list_crbd(CRBD) if it.kind == "straight"][::3]  # 8 of the 24
    ours, tmgem = [], []
    for it in items:
        gt = read_crp(it.gt_path)
        rows = detect_crbd_rows(cv2.imread(str(it.image_path)))
        ours.append(crda(rows.adjacent_u_px(3), gt).value)
        tmgem.append(crda(read_tmg(it.tmg_path), gt).value)
    assert np.mean(ours) > np.mean(tmgem) + 0.03, (np.mean(ours), np.mean(tmgem))


@pytest.mark.skipif(not (CRBD / "gt").is_dir(), reason=f"real CRBD data not found at {CRBD}")
def test_real_crbd_curved_rows_need_the_curved_model():
    from cropline.eval.crbd import CrbdOptions, detect_crbd_rows, list_crbd
    from cropline.eval.crda import crda, read_crp, read_tmg

    items = [it for it in list_crbd(CRBD) if it.kind == "curved"][1::6]  # 20 of the 117
    straight_only = CrbdOptions(rows=ImageRowDetector(center_degree=1))
    ours, straight, tmgem = [], [], []
    for it in items:
        gt, image = read_crp(it.gt_path), cv2.imread(str(it.image_path))
        ours.append(crda(detect_crbd_rows(image).adjacent_u_px(3), gt).value)
        straight.append(crda(detect_crbd_rows(image, straight_only).adjacent_u_px(3), gt).value)
        tmgem.append(crda(read_tmg(it.tmg_path), gt).value)
    # measured: ours 0.80, straight rows only 0.70, TMGEM 0.73
    assert np.mean(ours) > np.mean(straight) + 0.05, (np.mean(ours), np.mean(straight))
    assert np.mean(ours) > np.mean(tmgem) + 0.03, (np.mean(ours), np.mean(tmgem))


VIDEO = DATA / "maize_video" / "field_rows_856x480_60fps.mp4"


@pytest.mark.skipif(not VIDEO.is_file(), reason=f"real maize video not found at {VIDEO}")
def test_real_video_rows_are_found_and_steady_over_consecutive_frames():
    from cropline.detect.classical import ClassicalDetector

    cap = cv2.VideoCapture(str(VIDEO))
    det, finder = ClassicalDetector(), ImageRowDetector()
    centres, spacings, confidences = [], [], []
    for _ in range(12):
        ok, frame = cap.read()
        assert ok
        rows = finder(det.mask(frame))
        assert rows is not None
        cold = ImageRowDetector()(det.mask(frame), warm_start=False)
        assert abs(rows.spacing_px[-1] / cold.spacing_px[-1] - 1) < 0.25  # tracked ≈ searched afresh
        v = int(0.9 * frame.shape[0])
        centres.append(rows.center_u_px[v])
        spacings.append(rows.spacing_px[v])
        confidences.append(rows.confidence)
    cap.release()
    c, d = np.array(centres), np.array(spacings)
    assert np.min(confidences) > 0.2
    assert np.all((d > 0.2 * 856) & (d < 0.6 * 856))  # 3–4 rows across the bottom of the frame
    step = np.diff(c)
    step = step - np.round(step / d[1:]) * d[1:]  # a relabelled row 0 is not jitter
    assert np.median(np.abs(step) / d[1:]) < 0.05  # measured 0.031 (≈ 9 px at 856×480, 60 fps)


def test_listed_rows_are_bounded_for_any_fit():
    # a centre row that sweeps across 10⁵ px of the (work) image: every row it crosses used to be listed in u_px
    # (hundreds of thousands of columns, gigabytes for a 480-row image); now at most 2·1024 + 1 are
    from cropline.rows.image_rows import _MAX_LISTED_ROWS, _Center, _Fit, _to_image_rows

    fit = _Fit(_Center.line(500.0, -30_000.0, 0.002, 240.0, 240.0), np.array([0.1, 2.0]), (10.0, 230.0), 0.5)
    rows = _to_image_rows(fit, 320, 240, 1.0, 1.0, 1.0)
    assert rows.u_px.shape[1] <= 2 * _MAX_LISTED_ROWS + 1
    assert {-1, 0, 1} <= set(rows.k.tolist())


@pytest.mark.skipif(not VIDEO.is_file(), reason=f"real maize video not found at {VIDEO}")
def test_real_video_box_centre_rows_stay_near_the_image():
    # the forward model's sparse box centres: a curvature term used to slide the upper bands across hundreds of
    # rows (the centre row 18 image widths off the image at the top of the observed range by frame 4)
    from cropline.detect.factory import build_detector

    det = build_detector("forward", conf=0.25)
    finder = ImageRowDetector()
    cap = cv2.VideoCapture(str(VIDEO))
    worst = 0.0
    for _ in range(8):
        ok, frame = cap.read()
        assert ok
        h, w = frame.shape[:2]
        d = det(frame)
        rows = finder.from_points(d.centers_uv_px, (w, h), weights=d.confidence)
        if rows is None:
            continue
        top, bottom = (int(np.clip(x, 0, h - 1)) for x in rows.observed_v_px)
        c = rows.center_u_px[top:bottom + 1]
        worst = max(worst, float(np.nanmax(np.abs(c - w / 2))) / w)
    cap.release()
    assert worst < 3.0, worst  # the bound is 2.5 widths for the model's row (row 0 may be one spacing beside it)
