"""The whole per-frame pipeline on frames whose plants are known exactly (projected through the camera model).

The renderer of :mod:`cropline.synth` is tested separately; here the "detector" returns the exact projected
boxes of known ground plants, so any error comes from the pipeline's own geometry, fit and filter.
"""

from __future__ import annotations

import math
import re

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

#: A stand-in frame: plain soil colour (the fake detectors ignore the pixels, but a grey frame is refused as no_colour).
SOIL = np.full((480, 640, 3), (60, 90, 120), np.uint8)

MODEL = CameraModel(CameraIntrinsics.from_pinhole(421.5221, 411.4589, 332.4565, 249.8554, 640, 480),
                    CameraMount(height_mm=2500, pitch_deg=30))


class ProjectedPlants:
    """A detector that 'sees' known field plants for the current tractor pose, as boxes standing on the ground."""

    names = ("maize",)

    def __init__(self, plants_field_mm: np.ndarray, height_mm: float = 120.0, width_mm: float = 120.0) -> None:
        self.plants = plants_field_mm
        self.height_mm, self.width_mm = height_mm, width_mm
        self.pose = (0.0, 0.0, 0.0)

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        lat, fwd, hdg = self.pose
        xy = tractor_from_field_xy(self.plants, lat, fwd, hdg)
        xy = xy[(xy[:, 1] > 1000) & (xy[:, 1] < 12000)]
        base = MODEL.ground_to_pixel(xy)
        top = MODEL.tractor_to_pixel(np.column_stack((xy, np.full(len(xy), self.height_mm))))
        half_w = MODEL.ground_to_pixel(xy + [self.width_mm / 2, 0]) [:, 0] - base[:, 0]
        boxes = np.column_stack((base[:, 0] - half_w, top[:, 1], base[:, 0] + half_w, base[:, 1]))
        ok = (np.isfinite(boxes).all(axis=1) & (boxes[:, 2] > 0) & (boxes[:, 0] < 640) & (boxes[:, 3] > 0)
              & (boxes[:, 1] < 480))
        boxes = np.clip(boxes[ok], 0, [640, 480, 640, 480])
        return Detections(boxes, np.full(len(boxes), 0.9), np.zeros(len(boxes), dtype=np.int64))


def _field(seed: int = 0, missing: float = 0.1, weeds: int = 300) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = []
    for k in range(-3, 4):
        y = np.arange(0, 60_000, 300.0)
        y = y[rng.random(len(y)) > missing]
        pts.append(np.column_stack((k * 600 + rng.normal(0, 15, len(y)), y + rng.normal(0, 25, len(y)))))
    pts.append(np.column_stack((rng.uniform(-2000, 2000, weeds), rng.uniform(0, 60_000, weeds))))
    return np.vstack(pts)


@pytest.mark.parametrize("anchor", ["bottom", "center"])
def test_offset_tracks_sinusoidal_drive(anchor: str) -> None:
    det = ProjectedPlants(_field())
    pipe = OffsetPipeline(det, MODEL, PipelineConfig(anchor=anchor, speed_mps=0.625))
    image = SOIL
    errs, herrs = [], []
    for i in range(150):
        t = i / 30
        fwd = 0.625 * 1000 * t
        lat = 80 * math.sin(2 * math.pi * t / 8)
        hdg = math.degrees(math.atan(80 * 2 * math.pi / 8 * math.cos(2 * math.pi * t / 8) / 625))
        det.pose = (lat, fwd, hdg)
        r = pipe.process(image, t, i)
        if i >= 10:
            assert r.output.state == "tracking", r.message
            errs.append(r.output.offset_mm - offset_from_field_pose(lat, hdg))
            herrs.append(r.output.heading_deg - hdg)
    rmse = float(np.sqrt(np.mean(np.square(errs))))
    if anchor == "bottom":
        assert rmse < 10.0 and np.sqrt(np.mean(np.square(herrs))) < 0.5
    else:
        # the paper's box centre sits above the ground: projected, it lands too far ahead and too far out
        assert rmse < 40.0


def test_black_and_bad_frames_are_marked_and_coast() -> None:
    det = ProjectedPlants(_field(weeds=0))
    pipe = OffsetPipeline(det, MODEL)
    grey = SOIL
    for i in range(10):
        pipe.process(grey, i / 30, i)
    black = pipe.process(np.zeros((480, 640, 3), np.uint8), 10 / 30, 10)
    assert black.status == "black_frame" and black.output.state == "coasting"
    bad = pipe.process(None, 11 / 30, 11, error="truncated")
    assert bad.status == "bad_frame" and bad.message == "truncated"
    det.plants = np.zeros((0, 2))
    none = pipe.process(grey, 12 / 30, 12)
    assert none.status == "no_plants" and len(none.detections) == 0


def test_plant_height_is_measured_from_the_boxes() -> None:
    """Boxes standing 120 mm tall on the ground: the estimate recovers the height the anchors are projected at."""
    from cropline.rows.points import estimate_plant_height_mm

    det = ProjectedPlants(_field(weeds=0), height_mm=120.0)
    det.pose = (30.0, 1000.0, 1.0)
    est = estimate_plant_height_mm(det(np.zeros((480, 640, 3), np.uint8)), MODEL)
    assert est == pytest.approx(120.0, rel=0.03)
    pipe = OffsetPipeline(det, MODEL, PipelineConfig(anchor="center"))  # point height measured, not given
    for i in range(40):
        pipe.process(SOIL, i / 30, i)
    assert pipe.plant_height_mm == pytest.approx(120.0, rel=0.05)


def test_points_from_another_source_run_the_same_stages() -> None:
    """``process_points`` on the points ``process`` made from its own detections gives the same rows, offset and
    filter state, frame after frame; and exact ground points of a known drive give the known offset."""
    det = ProjectedPlants(_field())
    cfg = PipelineConfig(anchor="bottom", speed_mps=0.625, point_height_mm=0.0)
    by_image, by_points = OffsetPipeline(det, MODEL, cfg), OffsetPipeline(det, MODEL, cfg)
    errs = []
    for i in range(60):
        t = i / 30
        lat = 80 * math.sin(2 * math.pi * t / 8)
        hdg = math.degrees(math.atan(80 * 2 * math.pi / 8 * math.cos(2 * math.pi * t / 8) / 625))
        det.pose = (lat, 625 * t, hdg)
        a = by_image.process(SOIL, t, i)
        b = by_points.process_points(a.points, t, i, point_height_mm=0.0)
        assert b.status == a.status and b.measurement == a.measurement
        assert (b.output.offset_mm, b.output.state) == (a.output.offset_mm, a.output.state)
        assert len(b.detections) == 0 and b.paper is None
        if i >= 10:
            errs.append(b.output.offset_mm - offset_from_field_pose(lat, hdg))
    assert np.sqrt(np.mean(np.square(errs))) < 10.0
    empty = by_points.process_points(a.points.subset(np.zeros(len(a.points), bool)), 2.0, 60)
    assert empty.status == "no_plants" and empty.output.state == "coasting"


@pytest.mark.parametrize("ground_map", [False, True])
def test_points_without_rows_give_no_offset_while_weedy_rows_still_track(ground_map: bool) -> None:
    """Seedlings too small to tell from the weeds around them (growth stage V1 on a rendered drive: offsets 300 mm
    off at the median, reported as "tracking") look to the pipeline like points scattered over the field. A row
    fit lays its comb over them anyway; the offset must be absent, not a drifting guess. The same number of weeds
    around real rows leaves the rows tracked."""
    from cropline.rows.ground_map import DEFAULT_LENGTH_MM

    rng = np.random.default_rng(7)
    scatter = np.column_stack((rng.uniform(-2500, 2500, 6000), rng.uniform(0, 60_000, 6000)))
    weedy = np.vstack((_field(seed=7, weeds=0), scatter[:1400]))  # about as many weeds as plants
    cfg = PipelineConfig(anchor="bottom", speed_mps=0.625 * 2,
                         ground_map_mm=DEFAULT_LENGTH_MM if ground_map else 0.0, ground_map_yaw="points")
    for name, plants in (("scatter", scatter), ("weedy rows", weedy)):
        det = ProjectedPlants(plants)
        pipe = OffsetPipeline(det, MODEL, cfg)
        states, errs = [], []
        for i in range(90):
            t = i / 30
            det.pose = (40.0, 1250.0 * t, 0.0)
            out = pipe.process(SOIL, t, i).output
            states.append(out.state)
            if out.state == "tracking":
                errs.append(out.offset_mm - offset_from_field_pose(40.0, 0.0))
        if name == "scatter":
            assert states.count("lost") == 90, states
        else:
            assert states.count("tracking") >= 80 and np.sqrt(np.mean(np.square(errs))) < 15.0


def _rows_at(spacing_mm: float, seed: int = 11) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = []
    for k in range(-4, 5):
        y = np.arange(0, 60_000, 250.0)
        pts.append(np.column_stack((k * spacing_mm + rng.normal(0, 12, len(y)), y + rng.normal(0, 25, len(y)))))
    return np.vstack(pts)


def test_a_wrong_row_spacing_is_reported_not_acted_on() -> None:
    """760 mm rows (30 in, the usual maize spacing in the Americas) run with the default 600: the row-based plant
    point height absorbed the difference as a scale (it rose to 590 mm on 175 mm plants, a rendered drive) and the
    offsets, acted on at confidence 0.9, were a neighbouring row's, 600 mm off. Now the frames say why they are not
    measured and none is acted on; the same rows with the right spacing still track."""
    from cropline.offset.handoff import HandOff
    from cropline.offset.pipeline import SCALE_CONTRADICTION
    from cropline.rows.fit import RowFitConfig

    for configured in (600.0, 760.0):
        det = ProjectedPlants(_rows_at(760.0), height_mm=175.0)
        pipe = OffsetPipeline(det, MODEL, PipelineConfig(anchor="center", speed_mps=1.25,
                                                         row=RowFitConfig(row_spacing_mm=configured)))
        acted, errs, statuses, messages = 0, [], [], set()
        for i in range(90):
            t = i / 30
            det.pose = (40.0 + 30 * math.sin(t), 1250.0 * t, 0.0)
            r = pipe.process(SOIL, t, i)
            statuses.append(r.status)
            if r.status == SCALE_CONTRADICTION:
                messages.add(r.message)
            if r.output.state == "tracking" and r.output.confidence >= HandOff.min_confidence:
                acted += 1
                errs.append(r.output.offset_mm - offset_from_field_pose(det.pose[0], 0.0))
        if configured == 600.0:
            assert acted == 0, (acted, np.round(errs))
            assert statuses.count(SCALE_CONTRADICTION) >= 85, statuses
            seen = [float(m.group(1)) for m in map(re.compile(r"the rows look (\d+) mm apart, not "
                                                               r"--row-spacing-mm 600 ").match, messages) if m]
            assert seen and all(abs(v - 760.0) < 0.03 * 760.0 for v in seen), messages
        else:
            assert SCALE_CONTRADICTION not in statuses
            assert acted >= 80 and np.sqrt(np.mean(np.square(errs))) < 15.0


def test_the_run_summary_names_a_wrong_row_spacing(tmp_path) -> None:
    """A configuration error is the user's to hear about at the end of the run, not a CSV column to find."""
    import cv2

    from cropline.offset.run import run_offset

    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(30):
        cv2.imwrite(str(frames / f"{i:03d}.png"), SOIL)

    class Driving(ProjectedPlants):
        def __call__(self, image_bgr: np.ndarray) -> Detections:
            self.pose = (40.0, self.pose[1] + 1250.0 / 30, 0.0)
            return super().__call__(image_bgr)

    from cropline.sources import ImageFolderSource

    det = Driving(_rows_at(760.0), height_mm=175.0)
    summary = run_offset(ImageFolderSource(frames, fps=30.0),
                         lambda w, h: (OffsetPipeline(det, MODEL, PipelineConfig(anchor="center", speed_mps=1.25)),
                                       MODEL, None),
                         tmp_path / "out", write_video=False, progress=False)
    assert summary.statuses.get("scale_contradiction", 0) >= 25
    warning = [w for w in summary.warnings if "frames not measured" in w]
    assert len(warning) == 1 and "--row-spacing-mm 600" in warning[0], summary.warnings


def test_the_summary_blames_the_configuration_only_when_most_frames_contradict_it() -> None:
    from cropline.offset.run import scale_warning

    example = "the rows look 768 mm apart, not --row-spacing-mm 600 (plant point at 86 mm)"
    most, few = scale_warning(116, 120, example), scale_warning(23, 120, example)
    assert most.startswith("116 of 120 frames not measured: the rows look 768") and "check the row spacing" in most
    assert few.startswith("23 of 120 frames not measured") and "check" not in few and example in few
