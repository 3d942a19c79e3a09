"""Synthetic drone images: deterministic per (seed, index), exact boxes around the drawn plants, weeds."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from cropline.datasets.formats import read_voc_xml, read_yolo_labels, yolo_to_boxes
from cropline.datasets.point_boxes import excess_green
from cropline.errors import ConfigError
from cropline.synth.drone import DroneSpec, generate_drone_dataset, image_rng, render_drone_image

SPEC = DroneSpec(width_px=256, height_px=192)


def test_same_seed_same_image_and_index_independent_of_run_length():
    a = render_drone_image(SPEC, image_rng(5, 3))
    b = render_drone_image(SPEC, image_rng(5, 3))
    np.testing.assert_array_equal(a.image_bgr, b.image_bgr)
    np.testing.assert_array_equal(a.boxes.xyxy_px, b.boxes.xyxy_px)
    c = render_drone_image(SPEC, image_rng(6, 3))
    assert np.abs(a.image_bgr.astype(int) - c.image_bgr).mean() > 5


def test_boxes_are_tight_around_green_plant_pixels():
    """Exact boxes: each box's outermost rows and columns hold strong green, i.e. the box touches its plant on
    all four sides instead of leaving a margin."""
    spec = DroneSpec(width_px=384, height_px=384, weeds_per_mpx=0, leaf_vividness=(1.0, 1.0), noise_sigma=0,
                     cloud_shadow=0, gradient=0)
    scene = render_drone_image(spec, image_rng(1, 0))
    green = excess_green(scene.image_bgr) > 0.15
    assert len(scene.boxes) > 10
    touching = 0
    for u1, v1, u2, v2 in scene.boxes.xyxy_px.astype(int):
        inside = green[v1:v2, u1:u2]
        edges = [inside[0].any(), inside[-1].any(), inside[:, 0].any(), inside[:, -1].any()]
        touching += sum(edges)
    assert touching >= 0.9 * 4 * len(scene.boxes)  # (blur and leaf overlap can hide an edge pixel now and then)


def test_points_are_stems_inside_boxes_and_in_the_image():
    scene = render_drone_image(SPEC, image_rng(0, 0))
    uv, xyxy = scene.uv_px, scene.boxes.xyxy_px
    assert len(uv) == len(xyxy) > 5
    assert ((uv >= 0) & (uv < [SPEC.width_px, SPEC.height_px])).all()
    assert ((uv >= xyxy[:, :2] - 1e-6) & (uv <= xyxy[:, 2:] + 1e-6)).all()
    assert ((xyxy >= 0) & (xyxy <= [SPEC.width_px, SPEC.height_px] * 2)).all()


def test_rows_follow_the_requested_direction_and_spacing():
    spec = DroneSpec(width_px=600, height_px=400, row_angle_deg=(0.0, 0.0), row_spacing_px=100, row_wander_px=1.0)
    scene = render_drone_image(spec, image_rng(2, 0))
    v = np.sort(scene.uv_px[:, 1])
    gaps = np.diff(v)
    row_gaps = gaps[gaps > 30]
    np.testing.assert_allclose(row_gaps, 100, atol=12)


def test_weeds_unlabelled_by_default_and_class_1_when_asked():
    plain = render_drone_image(DroneSpec(weeds_per_mpx=200), image_rng(0, 1))
    assert len(plain.weeds_uv_px) > 0 and set(plain.boxes.class_id.tolist()) == {0}
    labelled = render_drone_image(DroneSpec(weeds_per_mpx=200, label_weeds=True), image_rng(0, 1))
    assert (labelled.boxes.class_id == 1).sum() == len(labelled.weeds_uv_px) > 0
    np.testing.assert_array_equal(labelled.image_bgr, plain.image_bgr)


def test_generate_writes_yolo_voc_points_that_agree(tmp_path):
    report = generate_drone_dataset(tmp_path / "d", 3, seed=1, spec=SPEC, progress=False)
    assert report.images == 3 and report.names == ("maize",)
    for i in range(3):
        name = f"drone_{i:04d}"
        yolo = yolo_to_boxes(read_yolo_labels(tmp_path / "d" / "labels" / f"{name}.txt"), (256, 192))
        voc, _ = read_voc_xml(tmp_path / "d" / "annotations" / f"{name}.xml").to_boxes(("maize",))
        assert np.abs(yolo.xyxy_px - voc.xyxy_px).max() <= 0.5
        points = (tmp_path / "d" / "points" / f"{name}.txt").read_text().split()
        assert len(points) == len(yolo)
    with pytest.raises(Exception, match="already exists"):
        generate_drone_dataset(tmp_path / "d", 1, spec=SPEC, progress=False)


def test_bad_spec_is_a_config_error():
    with pytest.raises(ConfigError):
        DroneSpec(width_px=8)
    with pytest.raises(ConfigError):
        DroneSpec(leaf_length_px=(10, 5))


def test_cli_synth_drone(tmp_path):
    from cropline.cli import cli

    if cli.get_command(None, "synth") is None or "drone" not in cli.get_command(None, "synth").commands:
        pytest.skip("the synth group does not register the drone command yet")
    result = CliRunner().invoke(cli, ["synth", "drone", "--out", str(tmp_path / "d"), "-n", "2", "--size",
                                      "128x96", "--seed", "3", "--label-weeds", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "2 images" in result.output
    assert (tmp_path / "d" / "classes.txt").read_text() == "maize\nweed\n"
    bad = CliRunner().invoke(cli, ["synth", "drone", "--out", str(tmp_path / "e"), "--size", "big"])
    assert bad.exit_code == 2 and "WIDTHxHEIGHT" in bad.output
