"""Forward-view synthetic scenes: plants land where the camera model says, look green on non-green ground, and the
renderer is deterministic, with the horizon, blur and noise where they belong."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from cropline.geometry import CameraIntrinsics, CameraModel, CameraMount, field_from_tractor_xy
from cropline.synth.field import FieldScene, FieldSpec
from cropline.synth.lighting import LightingSpec
from cropline.synth.paint import PlantPainter
from cropline.synth.plants import KIND_MAIZE, PlantLayout, build_meshes, layout_field, rosette_meshes
from cropline.synth.texture import TextureSpec

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
PAPER = CameraModel(CameraIntrinsics.from_pinhole(421.5221, 411.4589, 332.4565, 249.8554, 640, 480),
                    CameraMount(height_mm=2500.0, pitch_deg=30.0))
DISTORTED = CameraModel(
    CameraIntrinsics(np.array([[421.5, 0.0, 332.5], [0.0, 411.5, 249.9], [0.0, 0.0, 1.0]]),
                     np.array([-0.12, 0.05, 0.001, -0.0005, 0.0]), 640, 480),
    CameraMount(height_mm=1800.0, pitch_deg=38.0, roll_deg=2.0, yaw_deg=-3.0, lateral_mm=150.0, forward_mm=600.0))
# A small texture keeps scene construction to a fraction of a second; the look is the default one.
SMALL_TEXTURE = TextureSpec(texel_mm=4.0, tile_length_mm=2400.0, tile_rows=4)
FLAT_LIGHT = LightingSpec(plant_shadow=0.0, vignetting=0.0, brightness=1.0)


def small_spec(**overrides) -> FieldSpec:
    kw = dict(n_rows=5, length_mm=12_000.0, plant_range_mm=9_000.0, texture=SMALL_TEXTURE, weeds_per_m2=0.0)
    kw.update(overrides)
    return FieldSpec(**kw)


def exg(image_bgr: np.ndarray) -> np.ndarray:
    """Excess green 2G - R - B of a BGR image, float, shape (H, W)."""
    b, g, r = (image_bgr[..., i].astype(np.float64) for i in range(3))
    return 2 * g - r - b


# Ground points in the tractor frame (mm), spread over the view, far enough apart that their windows do not overlap.
TRACTOR_POINTS = np.array([[0.0, 2200.0], [-800.0, 2700.0], [850.0, 3300.0], [300.0, 4600.0], [-1300.0, 5600.0]])


@pytest.mark.parametrize("model", [PAPER, DISTORTED], ids=["paper-d435", "distorted-yawed"])
@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (130.0, 800.0, 4.0), (-90.0, 1500.0, -6.0)])
def test_field_plant_centroid_is_where_the_camera_model_says(model, pose):
    """Must show: a plant rendered at a known ground position appears where the camera model projects it (< 1 px).

    Flat point-symmetric rosettes (no height, so their centroid is their ground point to second order in their
    size) at known tractor-frame points; the expected pixel comes from ``ground_to_pixel`` alone, the measured one
    from the rendered image's excess-green coverage.
    """
    if model is DISTORTED:
        pts = TRACTOR_POINTS[[0, 1, 2, 3]] + [model.mount.lateral_mm, model.mount.forward_mm - 600.0]
    else:
        pts = TRACTOR_POINTS
    xy_field = field_from_tractor_xy(pts, *pose)
    layout = PlantLayout.single(xy_field, azimuth_deg=11.0)
    scene = FieldScene(small_spec(lighting=FLAT_LIGHT), model, layout=layout,
                       meshes=rosette_meshes(layout, leaf_length_mm=45.0, leaf_width_mm=20.0))
    frame = scene.render(*pose)
    expected = model.ground_to_pixel(pts)
    assert np.all(np.isfinite(expected)) and np.all((expected > 20) & (expected < [620, 460]))
    # The renderer's own record of the plants agrees with the camera model too.
    order = np.argsort(frame.plants.plant_id)
    assert np.array_equal(frame.plants.plant_id[order], np.arange(len(pts)))
    np.testing.assert_allclose(frame.plants.contact_uv_px[order], expected, atol=1e-9)

    g = exg(frame.image_bgr)
    plant_level = exg(np.array([[[55, 150, 70]]], dtype=np.uint8))[0, 0]
    soil_level = np.median(g)
    alpha = np.clip((g - soil_level - 8.0) / (plant_level - soil_level - 8.0), 0.0, 1.0)
    errors = []
    for (u, v), box in zip(expected, frame.plants.xyxy_px[order], strict=True):
        r = int(max(box[2] - box[0], box[3] - box[1]) / 2 + 4)
        i0, i1, j0, j1 = int(v) - r, int(v) + r + 1, int(u) - r, int(u) + r + 1
        a = alpha[i0:i1, j0:j1]
        jj, ii = np.meshgrid(np.arange(j0, j1) + 0.5, np.arange(i0, i1) + 0.5)
        centroid = np.array([(a * jj).sum() / a.sum(), (a * ii).sum() / a.sum()])
        errors.append(np.linalg.norm(centroid - (u, v)))
    print(f"centroid errors (px): {np.round(errors, 3)}")
    assert max(errors) < 1.0, f"centroid errors {np.round(errors, 3)} px"
    assert np.mean(errors) < 0.25, "a half-pixel convention slip (pixel centres at j + 0.5) would show here"


def test_field_upright_maize_rises_above_its_ground_point():
    """A V4 seedling's box centre sits well above its ground point; the stem foot is at the ground point."""
    pts = TRACTOR_POINTS[:4]
    layout = PlantLayout.single(field_from_tractor_xy(pts, 0.0, 0.0, 0.0), stage="V4")
    scene = FieldScene(small_spec(lighting=FLAT_LIGHT), PAPER, layout=layout,
                       meshes=build_meshes(layout, np.random.default_rng(3)))
    frame = scene.render(0.0, 0.0, 0.0)
    order = np.argsort(frame.plants.plant_id)
    contact = frame.plants.contact_uv_px[order]
    box = frame.plants.xyxy_px[order]
    centre_v = 0.5 * (box[:, 1] + box[:, 3])
    height_px = box[:, 3] - box[:, 1]
    assert np.all(centre_v < contact[:, 1] - 0.15 * height_px)
    assert np.all((box[:, 0] <= contact[:, 0]) & (contact[:, 0] <= box[:, 2]))
    assert np.all(box[:, 3] >= contact[:, 1] - 1.0)
    green = exg(frame.image_bgr) > 40
    for u, v in contact:
        assert green[int(v) - 2:int(v) + 3, int(u) - 2:int(u) + 3].any(), f"no green at the stem foot {u:.1f},{v:.1f}"


def test_field_projection_equals_camera_model():
    """The painter's BLAS-free projection is the camera model's ``tractor_to_pixel``, distortion included."""
    rng = np.random.default_rng(0)
    pts = np.column_stack((rng.uniform(-4000, 4000, 500), rng.uniform(-1000, 20000, 500), rng.uniform(0, 600, 500)))
    layout = PlantLayout.single(np.zeros((1, 2)))
    painter = PlantPainter(DISTORTED, layout, rosette_meshes(layout), 10_000.0)
    uv, depth = painter.project(pts)
    ref = DISTORTED.tractor_to_pixel(pts)
    assert np.array_equal(np.isnan(uv), np.isnan(ref))
    np.testing.assert_allclose(uv[np.isfinite(ref)], ref[np.isfinite(ref)], atol=1e-8)
    assert np.all(np.isnan(ref[depth <= 1.0]))  # behind the camera never projects
    w, h = DISTORTED.intrinsics.size
    assert np.all((ref[:, 0] > -2 * w) & (ref[:, 0] < 3 * w) | np.isnan(ref[:, 0]))  # nothing folds far off


def test_field_render_is_deterministic_for_a_seed():
    a = FieldScene(small_spec(weeds_per_m2=2.0), PAPER).render(40.0, 300.0, 1.5, noise_dn=3.0, noise_seed=5)
    b = FieldScene(small_spec(weeds_per_m2=2.0), PAPER).render(40.0, 300.0, 1.5, noise_dn=3.0, noise_seed=5)
    c = FieldScene(small_spec(weeds_per_m2=2.0, seed=1), PAPER).render(40.0, 300.0, 1.5, noise_dn=3.0, noise_seed=5)
    assert np.array_equal(a.image_bgr, b.image_bgr)
    assert np.array_equal(a.plants.xyxy_px, b.plants.xyxy_px)
    assert np.abs(a.image_bgr.astype(int) - c.image_bgr).mean() > 2.0


def test_field_plants_green_ground_not():
    """What a classical excess-green detector needs: plants green, soil and straw not."""
    scene = FieldScene(small_spec(weeds_per_m2=1.5), PAPER)
    frame = scene.render(0.0, 500.0, 0.0)
    green = exg(frame.image_bgr) > 30
    covered = np.zeros(green.shape, bool)
    for u1, v1, u2, v2 in frame.plants.xyxy_px:
        covered[int(v1):int(np.ceil(v2)) + 1, int(u1):int(np.ceil(u2)) + 1] = True
    near = slice(240, 480)  # ground well inside the plant range
    assert green[near][~covered[near]].mean() < 0.005
    big = (frame.plants.xyxy_px[:, 3] - frame.plants.xyxy_px[:, 1] > 15) & (frame.plants.kind == KIND_MAIZE)
    assert big.sum() >= 10
    fractions = [green[int(v1):int(v2), int(u1):int(u2)].mean() for u1, v1, u2, v2 in frame.plants.xyxy_px[big]]
    assert np.median(fractions) > 0.2
    assert frame.n_maize_visible() > 50


def test_field_horizon_row_matches_camera_model():
    """Sky above the camera model's horizon (v = 12 px for the paper's mount), textured ground below it."""
    frame = FieldScene(small_spec(lighting=FLAT_LIGHT), PAPER).render(0.0, 0.0, 0.0)  # no vignetting
    v_h = PAPER.horizon_v_px()
    assert 11.0 < v_h < 13.0
    img = frame.image_bgr.astype(np.float64)
    sky = img[: int(v_h) - 1]
    assert np.all(sky[..., 0] > sky[..., 2])  # blue above red: sky
    assert sky.std(axis=1).max() < 2.0  # no texture in the sky
    ground = img[int(v_h) + 60: int(v_h) + 80]
    assert ground.std(axis=1).mean() > 4.0


def test_field_motion_blur_smears_along_the_travel_direction():
    """Near the bottom the ground flows down the image: blur removes vertical detail far more than horizontal."""
    scene = FieldScene(small_spec(lighting=FLAT_LIGHT), PAPER)
    sharp = scene.render(0.0, 0.0, 0.0).image_bgr[300:].astype(np.float64).mean(axis=2)
    blurred = scene.render(0.0, 0.0, 0.0, motion_blur_mm=150.0).image_bgr[300:].astype(np.float64).mean(axis=2)

    def ratio(img):
        return np.abs(np.diff(img, axis=0)).mean() / np.abs(np.diff(img, axis=1)).mean()

    assert ratio(blurred) < 0.6 * ratio(sharp)


def test_field_sensor_noise_has_the_requested_sigma():
    scene = FieldScene(small_spec(lighting=FLAT_LIGHT), PAPER)
    clean = scene.render(0.0, 0.0, 0.0).image_bgr.astype(np.float64)
    noisy = scene.render(0.0, 0.0, 0.0, noise_dn=4.0, noise_seed=1).image_bgr.astype(np.float64)
    again = scene.render(0.0, 0.0, 0.0, noise_dn=4.0, noise_seed=1).image_bgr
    other = scene.render(0.0, 0.0, 0.0, noise_dn=4.0, noise_seed=2).image_bgr
    mid = (clean > 100) & (clean < 156)
    expected = 4.0 * np.sqrt(0.3 + 0.7 * clean[mid] / 128.0)
    measured = (noisy - clean)[mid].std()
    assert measured == pytest.approx(np.sqrt((expected ** 2).mean() + 1 / 12), rel=0.15)
    assert np.array_equal(noisy.astype(np.uint8), again) and not np.array_equal(again, other)


def test_field_layout_rows_spacing_missing_and_weeds():
    rng = np.random.default_rng(4)
    lay = layout_field(n_rows=7, row_spacing_mm=600.0, plant_spacing_mm=300.0, y_range_mm=(0.0, 60_000.0),
                       stage="V3", missing_rate=0.1, jitter_along_mm=0.0, jitter_across_mm=0.0, size_jitter=0.1,
                       weeds_per_m2=2.0, weed_row_clearance_mm=60.0, rng=rng)
    maize = lay.kind == KIND_MAIZE
    assert sorted(np.unique(lay.xy_field_mm[maize, 0])) == pytest.approx([-1800, -1200, -600, 0, 600, 1200, 1800])
    row0 = np.sort(lay.xy_field_mm[maize & (lay.row_index == 0), 1])
    assert np.diff(row0) == pytest.approx(np.full(len(row0) - 1, 300.0))
    assert lay.missing[maize].mean() == pytest.approx(0.1, abs=0.02)
    weeds = ~maize
    d_row = np.abs(lay.xy_field_mm[weeds, 0] - 600.0 * np.round(lay.xy_field_mm[weeds, 0] / 600.0))
    assert d_row.min() >= 60.0
    area_m2 = 7 * 0.6 * 60.0
    assert weeds.sum() / area_m2 == pytest.approx(2.0, rel=0.12)
    assert set(lay.species[weeds]) == {"broadleaf", "grass"}


def test_field_soil_and_plant_colours_resemble_the_real_maize_video():
    """Default look against the real straw-covered maize field frames: soil near-neutral and as bright, leaves as
    green (excess green within a factor of two)."""
    frames = sorted((DATA / "maize_video" / "frames").glob("*.jpg"))
    if not frames:
        pytest.skip(f"real maize_video frames not found under {DATA}")
    real_soil, real_exg = [], []
    for path in frames:
        low = cv2.imread(str(path))[540:]
        g = exg(low)
        real_soil.append(low[g < 20].mean(axis=0))
        real_exg.append(g[g >= 40].mean())
    synth = FieldScene(small_spec(texture=TextureSpec(tile_length_mm=2400.0, tile_rows=4)), PAPER)
    low = synth.render(0.0, 0.0, 0.0, noise_dn=2.0).image_bgr[240:]
    g = exg(low)
    soil = low[g < 20].mean(axis=0)
    assert np.abs(soil - np.mean(real_soil, axis=0)).max() < 30.0, (soil, np.mean(real_soil, axis=0))
    assert np.ptp(soil) < 25.0  # grey straw and soil, not orange
    assert 0.5 < g[g >= 40].mean() / np.mean(real_exg) < 2.0


def test_parts_far_outside_the_view_are_not_folded_back_into_it() -> None:
    """A barrel lens model turns over far outside the image; plants there must not paint across the middle.

    Seen on a 320x240 camera (k1 = -0.117) 2.6 m high: leaves beside the camera folded into a starburst
    over the image centre, and the offset pipeline then tracked a row two rows away (RMSE 1.1 m).
    """
    import numpy as np

    from cropline.geometry import CameraIntrinsics, CameraModel, CameraMount
    intr = CameraIntrinsics.from_pinhole(269.5, 269.2, 160.0, 120.0, 320, 240, (-0.117, 0.0, 0.0, 0.0, 0.0))
    r_max = intr.projectable_radius()
    r = np.linspace(1e-3, r_max, 500)
    rd = np.linalg.norm(intr.distort_normalized(np.column_stack((r, 0 * r))) - intr.distort_normalized(
        np.zeros((1, 2))), axis=1)
    assert np.all(np.diff(rd) > 0)  # one-to-one up to the limit
    r_out = np.linspace(r_max, 3 * r_max, 200)  # and not beyond it: the model turns over there
    rd_out = np.linalg.norm(intr.distort_normalized(np.column_stack((r_out, 0 * r_out))) - intr.distort_normalized(
        np.zeros((1, 2))), axis=1)
    assert np.any(np.diff(rd_out) <= 0)
    model = CameraModel(intr, CameraMount(2600.0, 38.0))
    from cropline.synth.paint import PlantPainter

    painter = PlantPainter.__new__(PlantPainter)  # only the projection is under test
    painter.model = model
    t = model.mount.camera_from_tractor
    painter._rot, painter._trans, painter._r2_max = t[:3, :3].copy(), t[:3, 3].copy(), r_max ** 2
    inside = np.array([[0.0, 4000.0, 0.0]])
    uv, _ = painter.project(inside)
    assert np.allclose(uv, model.tractor_to_pixel(inside), atol=1e-6)
    beside = np.array([[3000.0, 300.0, 200.0]])  # next to the camera, far outside the view
    assert np.isnan(painter.project(beside)[0]).all() and np.isnan(model.tractor_to_pixel(beside)).all()


@pytest.mark.parametrize("straw_cover", [0.0, 1e-6])
def test_a_bare_field_without_straw_renders(straw_cover):
    """``straw_cover`` 0 (bare soil) used to crash the texture (a reduction over no strands)."""
    from dataclasses import replace

    spec = small_spec(texture=replace(SMALL_TEXTURE, straw_cover=straw_cover))
    frame = FieldScene(spec, PAPER).render(0.0, 500.0, 0.0)
    straw = FieldScene(small_spec(), PAPER).render(0.0, 500.0, 0.0)
    soil = frame.image_bgr[300:].astype(np.float64)
    # no bright straw strands: the soil is darker and more even than the default field's
    assert soil.mean() < straw.image_bgr[300:].mean() - 10
    assert frame.n_maize_visible() > 50
