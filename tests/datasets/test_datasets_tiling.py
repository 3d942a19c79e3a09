"""Tiling geometry, box clipping, tile names, and tile → detect → stitch recovering the source boxes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cropline.datasets.boxes import ImageBoxes, iou_xyxy
from cropline.datasets.stitch import stitch_detections
from cropline.datasets.tiling import TileGrid, boxes_in_tile, parse_tile_name, points_in_tile, tile_name
from cropline.detect.base import Detections
from cropline.errors import ConfigError
from cropline.synth.drone import DroneSpec, image_rng, render_drone_image


def test_3x3_grid_partitions_an_evenly_divisible_image():
    w = TileGrid().windows((384, 384))
    assert len(w) == 9
    np.testing.assert_array_equal(w.xywh_px[:3], [[0, 0, 128, 128], [128, 0, 128, 128], [256, 0, 128, 128]])
    assert (w.row.tolist(), w.col.tolist()) == ([0, 0, 0, 1, 1, 1, 2, 2, 2], [0, 1, 2] * 3)


@settings(max_examples=60, deadline=None)
@given(width=st.integers(16, 5000), height=st.integers(16, 3000), rows=st.integers(1, 5), cols=st.integers(1, 5),
       overlap=st.integers(0, 8))
def test_tiles_cover_the_image_and_overlap_as_asked(width, height, rows, cols, overlap):
    grid = TileGrid(rows=rows, cols=cols, overlap_px=overlap)
    w = grid.windows((width, height))
    x0, y0, tw, th = w.xywh_px.T
    assert x0.min() == 0 and y0.min() == 0 and (x0 + tw).max() == width and (y0 + th).max() == height
    xs, widths = x0[w.row == 0], tw[w.row == 0]
    if overlap == 0:  # an exact partition: each tile starts where the previous ends, sizes within 1 px
        np.testing.assert_array_equal(xs[1:], (xs + widths)[:-1])
        assert widths.max() - widths.min() <= 1
    else:  # equal sizes; neighbours overlap by the asked amount (+1 px from rounding)
        assert len(set(tw)) == 1 and len(set(th)) == 1
        if cols > 1 and widths[0] < width:
            gaps = (xs + widths)[:-1] - xs[1:]
            assert gaps.min() >= min(overlap, widths[0]) - 1 and gaps.max() <= overlap + 1


def test_overlap_fraction_is_a_fraction_of_the_tile():
    w = TileGrid(rows=1, cols=3, overlap_fraction=0.2).windows((1000, 100))
    tile = w.xywh_px[0, 2]
    overlap = tile - (w.xywh_px[1, 0] - w.xywh_px[0, 0])
    assert abs(overlap / tile - 0.2) < 0.01


def test_grid_rejects_bad_settings():
    with pytest.raises(ConfigError):
        TileGrid(rows=0)
    with pytest.raises(ConfigError):
        TileGrid(overlap_px=10, overlap_fraction=0.1)
    with pytest.raises(ConfigError):
        TileGrid(min_visible=0.0)


def test_box_cut_by_a_border_is_clipped_with_its_visible_fractions():
    boxes = ImageBoxes(np.array([[118.0, 10, 148, 20]]), np.array([0]), (384, 384))  # 10 px left, 20 px right
    w = TileGrid().windows((384, 384))
    left = boxes_in_tile(boxes, w, 0, 0.25)
    right = boxes_in_tile(boxes, w, 1, 0.25)
    np.testing.assert_allclose(left.boxes.xyxy_px, [[118, 10, 128, 20]])
    np.testing.assert_allclose(right.boxes.xyxy_px, [[0, 10, 20, 20]])
    np.testing.assert_allclose([left.visible_fraction[0], right.visible_fraction[0]], [1 / 3, 2 / 3])
    assert len(boxes_in_tile(boxes, w, 0, 0.5).boxes) == 0  # below min_visible: dropped


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31), rows=st.integers(1, 4), cols=st.integers(1, 4))
def test_without_overlap_min_visible_quarter_keeps_every_box(seed, rows, cols):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(0, 300, (40, 2))
    xyxy = np.column_stack((lo, lo + rng.uniform(1, 90, (40, 2))))
    boxes = ImageBoxes(np.minimum(xyxy, 384), np.zeros(40), (384, 384))
    boxes = boxes[boxes.area_px2 > 0]
    grid = TileGrid(rows=rows, cols=cols, min_visible=0.25)
    w = grid.windows((384, 384))
    kept = np.zeros(len(boxes), bool)
    total_fraction = np.zeros(len(boxes))
    for t in range(len(w)):
        tb = boxes_in_tile(boxes, w, t, 1e-12)
        total_fraction[tb.source_index] += tb.visible_fraction
        kept[boxes_in_tile(boxes, w, t, grid.min_visible).source_index] = True
    assert kept.all()
    np.testing.assert_allclose(total_fraction, 1.0, atol=1e-9)  # no overlap: pieces add up to the box


def test_tile_names_trace_back():
    assert tile_name("500001", 0, 2, ".jpg") == "500001__r0c2.jpg"
    assert parse_tile_name("plot__7__r2c10") == ("plot__7", 2, 10)
    assert parse_tile_name("500001") is None


def test_points_in_tile_are_in_tile_pixels():
    w = TileGrid(rows=1, cols=2).windows((200, 50))
    uv = np.array([[10.0, 5], [150, 40], [100, 0]])
    np.testing.assert_array_equal(points_in_tile(uv, w, 1), [[50, 40], [0, 0]])


def _oracle_stitch(image_index: int, grid: TileGrid, min_visible: float):
    """Tile a synthetic image, 'detect' each tile's ground truth, stitch back; return truth and stitched."""
    scene = render_drone_image(DroneSpec(width_px=384, height_px=384), image_rng(7, image_index))
    windows = grid.windows((384, 384))
    per_tile = []
    for t in range(len(windows)):
        tb = boxes_in_tile(scene.boxes, windows, t, min_visible).boxes
        per_tile.append(Detections(tb.xyxy_px, np.full(len(tb), 0.9), tb.class_id))
    return scene.boxes, stitch_detections(per_tile, windows)


@pytest.mark.parametrize(("overlap_px", "min_visible"), [(48, 0.25), (0, 1e-9)])
def test_tile_detect_stitch_recovers_source_boxes(overlap_px, min_visible):
    """Must-show: with overlap (≥ the largest plant) every box is whole in some tile; without overlap every
    piece is detected. Either way the stitched set equals the source boxes: IoU ≥ 0.99, no duplicates."""
    n_truth = 0
    for i in range(6):
        truth, stitched = _oracle_stitch(i, TileGrid(overlap_px=overlap_px, min_visible=min_visible), min_visible)
        assert len(stitched) == len(truth)
        iou = iou_xyxy(truth.xyxy_px, stitched.xyxy_px)
        assert iou.max(axis=1).min() >= 0.99
        assert (iou > 0.5).sum(axis=1).max() == 1  # no source box matched twice (no overlap duplicates)
        n_truth += len(truth)
    assert n_truth > 100


def test_stitch_merges_jittered_duplicates_from_overlapping_tiles():
    """A real detector's two copies of one plant in two overlapping tiles are not identical: still one box."""
    grid = TileGrid(rows=1, cols=2, overlap_px=60)
    w = grid.windows((300, 100))  # tiles [0, 180) and [120, 300)
    plant = np.array([130.0, 40, 160, 70])
    copy_a = plant - [0, 0, 0, 0] + [1, -1, 1, 0]
    copy_b = plant - [120, 0, 120, 0] + [-1, 0, 0, 1]
    dets = [Detections(copy_a[None], [0.8], [0]), Detections(copy_b[None], [0.6], [0])]
    out = stitch_detections(dets, w)
    assert len(out) == 1 and out.confidence[0] == 0.8
    assert iou_xyxy(plant[None], out.xyxy_px)[0, 0] > 0.9


def test_stitch_keeps_neighbours_of_one_tile_apart():
    """Two plants detected in the same tile are two objects, even if a third box overlaps both."""
    w = TileGrid(rows=1, cols=2, overlap_px=60).windows((300, 100))
    tile0 = Detections(np.array([[125.0, 40, 145, 60], [140, 40, 160, 60]]), [0.9, 0.9], [0, 0])
    tile1 = Detections(np.array([[5.0, 40, 25, 60], [20, 40, 40, 60]]), [0.9, 0.9], [0, 0])
    out = stitch_detections([tile0, tile1], w)
    assert len(out) == 2


def test_stitch_count_survives_detector_jitter():
    """Tile boxes jittered by σ = 1 px per side (a real detector's noise): the stitched count stays within 2 %
    of the source count (merging does not hinge on exact edges)."""
    rng = np.random.default_rng(0)
    n_truth = n_stitched = 0
    for i in range(8):
        scene = render_drone_image(DroneSpec(width_px=384, height_px=384), image_rng(21, i))
        windows = TileGrid(overlap_px=48).windows((384, 384))
        per_tile = []
        for t in range(len(windows)):
            tb = boxes_in_tile(scene.boxes, windows, t, 0.25).boxes
            noisy = np.sort((tb.xyxy_px + rng.normal(0, 1.0, tb.xyxy_px.shape)).reshape(-1, 2, 2), axis=1)
            per_tile.append(Detections(noisy.reshape(-1, 4), np.full(len(tb), 0.9), tb.class_id))
        n_truth += len(scene.boxes)
        n_stitched += len(stitch_detections(per_tile, windows))
    assert abs(n_stitched - n_truth) <= 0.02 * n_truth
