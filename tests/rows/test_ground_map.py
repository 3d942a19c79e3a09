"""The ground map: plant points carried behind the view by odometry and a gyro (known answers)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.detect.base import Detections
from cropline.geometry import (
    CameraIntrinsics,
    CameraModel,
    CameraMount,
    offset_from_field_pose,
    tractor_from_field_xy,
)
from cropline.offset.pipeline import OffsetPipeline, PipelineConfig
from cropline.rows.fit import RowFitConfig
from cropline.rows.ground_map import GroundMap, move_points
from cropline.rows.height import shift_points_to_height


def test_motion_matches_the_frames_module() -> None:
    """A point's coordinates in the next tractor frame, for a move along the mean heading (the convention of
    :mod:`cropline.geometry.frames`: heading clockwise, turning right is positive)."""
    rng = np.random.default_rng(0)
    field = rng.uniform([-3000, 0], [3000, 9000], (50, 2))
    for h1, h2, ds in ((0.0, 0.0, 300.0), (3.0, 3.6, 250.0), (-5.0, -7.0, 40.0), (10.0, 4.0, 900.0)):
        mean = math.radians((h1 + h2) / 2)
        lat1, y1 = 50.0, 1000.0
        lat2, y2 = lat1 + ds * math.sin(mean), y1 + ds * math.cos(mean)
        before = tractor_from_field_xy(field, lat1, y1, h1)
        after = tractor_from_field_xy(field, lat2, y2, h2)
        np.testing.assert_allclose(move_points(before, ds, math.radians(h2 - h1)), after, atol=1e-9)
    # turning right, what was straight ahead is now to the left
    assert move_points(np.array([[0.0, 5000.0]]), 0.0, math.radians(2.0))[0, 0] < 0


def test_strips_tile_the_ground_once_and_follow_the_height() -> None:
    """Driving straight over a grid of points: each point that left the view is in the map exactly once, where it
    really is; a point projected at 50 mm slides along its own ray to the ground when asked for height 0."""
    plants = np.array([[x, y] for x in (-750.0, 0.0, 750.0) for y in np.arange(0.0, 6000.0, 97.0)])
    gmap = GroundMap(2500.0)
    near, far, v, fps = 1500.0, 5000.0, 1.5, 15.0
    for i in range(40):
        t = i / fps
        assert gmap.advance(t, v, 0.0)
        xy = plants - [0.0, v * 1000 * t]
        seen = xy[(xy[:, 1] >= near) & (xy[:, 1] <= far)]
        gmap.add(seen, np.ones(len(seen)), near, 0.0, np.array([0.0, 0.0, 1200.0]))
    t = 40 / fps
    gmap.advance(t, v, 0.0)
    got, _ = gmap.behind(near)
    truth = plants - [0.0, v * 1000 * t]
    # the last add kept points down to 2500 mm behind the near edge; they have moved one frame (100 mm) since
    oldest = near - 2500.0 - v * 1000 / fps
    assert not np.any(np.abs(truth[:, 1] - oldest) < 1.0) and not np.any(np.abs(truth[:, 1] - near) < 1.0)
    passed = truth[(truth[:, 1] < near) & (truth[:, 1] >= oldest)]
    assert len(got) == len(passed) == len(set(map(tuple, np.round(got, 6))))
    assert sorted(map(tuple, np.round(got, 6))) == sorted(map(tuple, np.round(passed, 6)))

    camera = np.array([100.0, -300.0, 1200.0])
    ground = np.array([[400.0, 2000.0], [-800.0, 1800.0]])
    raised = shift_points_to_height(ground, 0.0, 50.0, camera)
    high = GroundMap(5000.0)
    high.advance(0.0, 10.0, 0.0)
    high.advance(0.1, 10.0, 0.0)  # 1 m a frame: both points are in the strip [1000, 2000)
    high.add(raised, np.ones(2), 1000.0, 50.0, camera)
    assert len(high) == 2
    high.advance(0.11, 10.0, 0.0)  # 100 mm on
    moved, _ = high.behind(near_mm=10_000.0, z_mm=0.0)
    np.testing.assert_allclose(moved, ground - [0.0, 100.0], atol=1e-9)


def test_unknown_motion_clears_the_map() -> None:
    gmap = GroundMap(3000.0)
    assert gmap.advance(0.0, 1.0, 0.0)
    gmap.advance(0.1, 1.0, 0.0)
    gmap.add(np.array([[0.0, 1550.0]]), np.ones(1), 1500.0, 0.0, np.zeros(3))
    assert len(gmap) == 1
    assert not gmap.advance(0.2, 1.0, None) and len(gmap) == 0  # no gyro
    gmap.advance(0.3, 1.0, 0.0)
    gmap.advance(0.4, 1.0, 0.0)
    gmap.add(np.array([[0.0, 1550.0]]), np.ones(1), 1500.0, 0.0, np.zeros(3))
    assert len(gmap) == 1
    assert not gmap.advance(5.0, 1.0, 0.0) and len(gmap) == 0  # a long pause
    assert not gmap.advance(5.1, math.nan, 0.0)
    with pytest.raises(ValueError, match="length_mm"):
        GroundMap(0.0)


#: A camera that looks steeply down: it sees 0.6 … 3.3 m ahead; the implement is 0.8 m behind the tractor origin.
STEEP = CameraModel(CameraIntrinsics.from_pinhole(600.0, 600.0, 400.0, 300.0, 800, 600),
                    CameraMount(height_mm=1200, pitch_deg=45))


class ExactPlants:
    """A detector that returns tiny boxes at the exact image points of known ground plants (bottom anchor)."""

    names = ("maize",)

    def __init__(self, plants_field_mm: np.ndarray, noise_px: float, seed: int = 0) -> None:
        self.plants, self.noise_px = plants_field_mm, noise_px
        self.rng = np.random.default_rng(seed)
        self.pose = (0.0, 0.0, 0.0)

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        xy = tractor_from_field_xy(self.plants, *self.pose)
        xy = xy[(xy[:, 1] > 300) & (xy[:, 1] < 6000)]
        uv = STEEP.ground_to_pixel(xy)
        uv = uv[np.isfinite(uv).all(axis=1) & (uv[:, 0] > 2) & (uv[:, 0] < 798) & (uv[:, 1] > 2) & (uv[:, 1] < 598)]
        uv = uv + self.rng.normal(0, self.noise_px, uv.shape)
        boxes = np.column_stack((uv[:, 0] - 2, uv[:, 1] - 4, uv[:, 0] + 2, uv[:, 1]))
        return Detections(boxes, np.full(len(boxes), 0.9), np.zeros(len(boxes), dtype=np.int64))


def test_the_map_cuts_the_offset_error_of_a_short_view() -> None:
    """A steep camera sees the rows only from 0.6 m ahead; the implement is 0.8 m behind. With noisy plant points
    the single-frame fit is extrapolated 1.4 m or more; the map puts measured plants at the implement."""
    rng = np.random.default_rng(3)
    rows = [np.column_stack((k * 750 + rng.normal(0, 10, 300), np.arange(0.0, 60_000.0, 200.0)))
            for k in range(-2, 3)]
    plants = np.vstack(rows)
    implement = (0.0, -800.0)
    results = {}
    for length in (0.0, 3000.0):
        det = ExactPlants(plants, noise_px=6.0)
        pipe = OffsetPipeline(det, STEEP, PipelineConfig(anchor="bottom", speed_mps=1.4, ground_map_mm=length,
                                                         implement_xy_tractor_mm=implement,
                                                         row=RowFitConfig(row_spacing_mm=750.0)))
        soil = np.full((600, 800, 3), (60, 90, 120), np.uint8)
        errors, mapped = [], []
        previous = None
        for i in range(150):
            t = i / 15
            fwd = 1400.0 * t
            lat = 60 * math.sin(2 * math.pi * fwd / 20_000)
            hdg = math.degrees(math.atan(60 * 2 * math.pi / 20_000 * math.cos(2 * math.pi * fwd / 20_000)))
            rate = 0.0 if previous is None else (hdg - previous) * 15
            previous = hdg
            det.pose = (lat, fwd, hdg)
            r = pipe.process(soil, t, i, yaw_rate_dps=rate)
            assert r.fit is None or len(r.fit.row_index) == len(r.points)
            mapped.append(r.map_points)
            if i >= 75 and r.measurement is not None:  # after the map has filled (5 m)
                errors.append(r.measurement.offset_mm - offset_from_field_pose(lat, hdg, implement))
        results[length] = (float(np.sqrt(np.mean(np.square(errors)))), len(errors), max(mapped))
    (off, n_off, m_off), (on, n_on, m_on) = results[0.0], results[3000.0]
    assert n_off == n_on == 75 and m_off == 0 and m_on > 30
    assert on < 0.6 * off, results


@pytest.mark.parametrize("turn", ["gyro", "points"])
def test_with_the_map_a_short_view_finds_the_bend_it_cannot_see_alone(turn: str) -> None:
    """The steep camera on a 150 m bend: its 0.6–3.3 m view never holds enough of the bend to choose the curve, so
    a frame alone takes a line, and with the map the line through the carried and the seen plants (a chord of
    the arc) missed the implement by 16 mm RMS (1.6 mm now). The frame and the map together choose the curve.
    The map turned by the plants both frames saw instead of the gyro: 3.6 mm."""
    from cropline.synth.curves import RowShape, offsets_along_curve

    shape = RowShape("arc", radius_m=150.0)
    rng = np.random.default_rng(4)
    y = np.arange(-5000.0, 60_000.0, 200.0)
    plants = np.vstack([np.column_stack((k * 750 + shape.c(y) + rng.normal(0, 10, len(y)), y))
                        for k in range(-2, 3)])
    implement = (0.0, -800.0)
    det = ExactPlants(plants, noise_px=4.0)
    pipe = OffsetPipeline(det, STEEP, PipelineConfig(anchor="bottom", speed_mps=1.4, ground_map_mm=6000.0,
                                                     implement_xy_tractor_mm=implement, ground_map_yaw=turn,
                                                     row=RowFitConfig(row_spacing_mm=750.0)))
    soil = np.full((600, 800, 3), (60, 90, 120), np.uint8)
    errors, curved, previous = [], [], None
    for i in range(150):
        t = i / 15
        fwd = 1400.0 * t
        lat = 40.0 + shape.c(np.array(fwd))
        hdg = math.degrees(math.atan(shape.c(np.array(fwd), 1)))
        rate = 0.0 if previous is None else (hdg - previous) * 15
        previous = hdg
        det.pose = (float(lat), fwd, float(hdg))
        r = pipe.process(soil, t, i, yaw_rate_dps=rate if turn == "gyro" else None)
        if i >= 75 and r.measurement is not None:  # after the map has filled
            truth = offsets_along_curve(shape, np.array([lat]), np.array([fwd]), np.array([hdg]), implement)[0][0]
            errors.append(r.measurement.offset_mm - truth)
            curved.append(r.fit.curved)
    assert len(errors) == 75 and np.mean(curved) > 0.8
    assert float(np.sqrt(np.mean(np.square(errors)))) < 6.0
