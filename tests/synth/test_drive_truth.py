"""Trajectories, drive timing, and the drive's ground truth: the CSV offset is the geometry's answer for the pose,
and the rendered plants of the centre row put the row exactly there."""

from __future__ import annotations

import csv
import json
import math

import cv2
import numpy as np
import pytest

from cropline.errors import InputError
from cropline.geometry import (
    CameraFile,
    CameraIntrinsics,
    CameraMount,
    load_camera_file,
    offset_from_field_pose,
)
from cropline.synth.drive import DriveSpec, drive_poses, read_ground_truth, render_drive
from cropline.synth.field import FieldSpec
from cropline.synth.lighting import LightingSpec
from cropline.synth.texture import TextureSpec
from cropline.synth.trajectory import TrajectorySpec, trajectory

SMALL_TEXTURE = TextureSpec(texel_mm=4.0, tile_length_mm=2400.0, tile_rows=4)


def test_drive_trajectory_components_known_values():
    y = np.array([0.0, 2000.0, 3000.0, 3500.0, 4000.0, 9000.0])
    step = trajectory(TrajectorySpec(kinds=("step",), step_mm=40.0, step_at_m=3.0, step_ramp_m=1.0), y)
    np.testing.assert_allclose(step.lateral_mm, [0, 0, 0, 20, 40, 40], atol=1e-9)
    # Steepest at mid-ramp: slope = 40 * pi / 2 / 1000 per mm.
    assert step.heading_deg[3] == pytest.approx(math.degrees(math.atan(40 * math.pi / 2000)))
    assert step.heading_deg[0] == 0.0 and step.heading_deg[-1] == 0.0
    sine = trajectory(TrajectorySpec(kinds=("constant", "sine"), initial_mm=25.0, amplitude_mm=80.0, period_m=8.0),
                      np.array([0.0, 2000.0, 4000.0, 6000.0]))
    np.testing.assert_allclose(sine.lateral_mm, [25, 105, 25, -55], atol=1e-9)
    k = 2 * math.pi / 8000.0
    assert sine.heading_deg[0] == pytest.approx(math.degrees(math.atan(80 * k)))
    fixed = trajectory(TrajectorySpec(kinds=("sine",), heading="fixed", heading_deg=-2.5), y)
    assert np.all(fixed.heading_deg == -2.5)


def test_drive_follow_heading_is_the_path_direction():
    """d lateral / d s = sin(heading) along the travelled path, for every component together."""
    spec = TrajectorySpec(kinds=("constant", "step", "sine", "random_walk"), initial_mm=-30.0, walk_mm_per_sqrt_m=40.0)
    y = np.arange(0.0, 20_000.0, 2.0)
    tr = trajectory(spec, y, seed=3)
    dlat, dy = np.diff(tr.lateral_mm), np.diff(y)
    ds = np.hypot(dy, dlat)
    mid_heading = np.radians(0.5 * (tr.heading_deg[1:] + tr.heading_deg[:-1]))
    np.testing.assert_allclose(dlat / ds, np.sin(mid_heading), atol=2e-4)


def test_drive_random_walk_is_a_fixed_function_of_distance():
    spec = TrajectorySpec(kinds=("random_walk",), walk_mm_per_sqrt_m=30.0)
    full = trajectory(spec, np.linspace(-5000.0, 40_000.0, 901), seed=7)
    part = trajectory(spec, np.array([-5000.0, 0.0, 12_500.0, 40_000.0]), seed=7)
    np.testing.assert_allclose(part.lateral_mm, full.lateral_mm[[0, 100, 350, 900]], atol=1e-9)
    assert part.lateral_mm[1] == 0.0
    other = trajectory(spec, np.array([40_000.0]), seed=8)
    assert other.lateral_mm[0] != pytest.approx(part.lateral_mm[-1])
    # Strength: the spread over many seeds after 16 m is about 30 mm * sqrt(16).
    ends = [trajectory(spec, np.array([16_000.0]), seed=s).lateral_mm[0] for s in range(60)]
    assert np.std(ends) == pytest.approx(120.0, rel=0.3)


def test_drive_poses_follow_the_speed_along_the_path():
    spec = DriveSpec(speed_kmh=2.25, fps=30.0, duration_s=4.0,
                     trajectory=TrajectorySpec(kinds=("sine",), amplitude_mm=150.0, period_m=3.0))
    poses = drive_poses(spec)
    assert len(poses) == 120
    np.testing.assert_allclose(poses.time_s, np.arange(120) / 30.0)
    tr = poses.track
    step_mm = np.hypot(np.diff(tr.distance_mm), np.diff(tr.lateral_mm))
    # The path length per frame is speed / fps (a chord over a 21 mm stretch of a gentle bend is as long).
    np.testing.assert_allclose(step_mm, 2250.0 / 3.6 / 30.0, rtol=1e-4)
    assert np.ptp(tr.distance_mm[1:] - tr.distance_mm[:-1]) > 0.05  # slower along the rows where the path bends
    by_distance = drive_poses(DriveSpec(distance_m=5.0, fps=10.0))
    assert by_distance.track.distance_mm[0] == 0.0
    assert by_distance.track.distance_mm[-1] == pytest.approx(5000.0, abs=1560 / 3.6 / 10)


def _tiny_drive(tmp_path, camera: CameraFile, trajectory_spec: TrajectorySpec, name: str = "drive"):
    field = FieldSpec(n_rows=5, texture=SMALL_TEXTURE, plant_range_mm=9000.0, jitter_along_mm=0.0,
                      jitter_across_mm=0.0, missing_rate=0.0, weeds_per_m2=0.5,
                      lighting=LightingSpec(plant_shadow=0.3))
    spec = DriveSpec(speed_kmh=1.56, fps=4.0, duration_s=1.0, start_mm=1000.0, trajectory=trajectory_spec,
                     field=field, noise_dn=1.0, seed=2)
    return render_drive(spec, camera, tmp_path / name, progress=False)


CAMERA = CameraFile(CameraIntrinsics.from_pinhole(421.5221, 411.4589, 332.4565, 249.8554, 640, 480),
                    CameraMount(height_mm=2500.0, pitch_deg=30.0, lateral_mm=120.0, forward_mm=400.0),
                    implement_xy_tractor_mm=(-60.0, -1800.0), camera_name="test_cam")


def test_drive_ground_truth_offset_is_the_geometry_answer(tmp_path):
    """Must show: the CSV's offsets are offset_from_field_pose for the same pose — and the rendered centre-row
    plants, back-projected from their pixels through the camera file written beside the video, put the row there."""
    traj = TrajectorySpec(kinds=("constant", "sine"), initial_mm=70.0, amplitude_mm=60.0, period_m=4.0,
                          heading="fixed", heading_deg=3.0)
    result = _tiny_drive(tmp_path, CAMERA, traj)
    out = result.out_dir
    # the output marker (.cropline-output, cropline.fileio) is a hidden file of every output folder
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["boxes.csv", "camera.yaml", "drive.json", "drive.mp4",
                                                     "ground_truth.csv", "plants.csv", "yaw.csv"]
    gt = read_ground_truth(out / "ground_truth.csv")
    from cropline.offset.motion import read_yaw_log

    yaw = read_yaw_log(out / "yaw.csv")  # straight rows: the world heading is the heading to the rows
    np.testing.assert_allclose(yaw.time_s, gt["time_s"], atol=1e-6)
    np.testing.assert_allclose(yaw.heading_deg, gt["heading_deg"], atol=1e-5)
    assert list(gt["frame"]) == [0, 1, 2, 3]
    for k in range(4):
        pose = (gt["lateral_mm"][k], gt["heading_deg"][k])
        assert gt["offset_mm"][k] == pytest.approx(offset_from_field_pose(*pose, (-60.0, -1800.0)), abs=1e-3)
        assert gt["camera_offset_mm"][k] == pytest.approx(offset_from_field_pose(*pose, (120.0, 400.0)), abs=1e-3)
    # With heading 0 the offset would be the lateral position itself; here the heading makes the points differ.
    assert np.all(np.abs(gt["offset_mm"] - gt["camera_offset_mm"]) > 50.0)

    camera = load_camera_file(out / "camera.yaml")
    assert camera.implement_xy_tractor_mm == (-60.0, -1800.0)
    model = camera.model()
    with open(out / "plants.csv", newline="") as fh:
        plants = list(csv.DictReader(fh))
    centre_row = {int(p["id"]) for p in plants if p["kind"] == "maize" and abs(float(p["x_field_mm"])) < 1e-6}
    with open(out / "boxes.csv", newline="") as fh:
        boxes = list(csv.DictReader(fh))
    for k in range(4):
        uv = np.array([[float(b["u_contact_px"]), float(b["v_contact_px"])] for b in boxes
                       if int(b["frame"]) == k and int(b["plant_id"]) in centre_row])
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < 640) & (uv[:, 1] >= 0) & (uv[:, 1] < 480)
        xy = model.pixel_to_ground(uv[inside])
        assert len(xy) >= 8
        slope, x0 = np.polyfit(xy[:, 1], xy[:, 0], 1)
        offset = -60.0 - (x0 + slope * -1800.0)
        assert offset == pytest.approx(gt["offset_mm"][k], abs=0.5)
        assert -math.degrees(math.atan(slope)) == pytest.approx(gt["heading_deg"][k], abs=0.02)
    assert np.all(gt["n_plants_visible"] > 20)


def test_drive_outputs_video_metadata_and_refuses_to_overwrite(tmp_path):
    traj = TrajectorySpec(kinds=("step",), step_at_m=1.05, step_ramp_m=0.2, step_mm=40.0)
    result = _tiny_drive(tmp_path, CAMERA, traj)
    cap = cv2.VideoCapture(str(result.video_path))
    n, size = 0, None
    while True:
        ok, img = cap.read()
        if not ok:
            break
        n, size = n + 1, img.shape
    cap.release()
    assert n == 4 and size == (480, 640, 3)
    meta = json.loads((result.out_dir / "drive.json").read_text())
    assert meta["seed"] == 2 and meta["n_frames"] == 4 and meta["n_rows"] == 5
    assert meta["drive"]["trajectory"]["kinds"] == ["step"] and meta["drive"]["speed_kmh"] == 1.56
    gt = read_ground_truth(result.ground_truth_path)
    assert gt["distance_mm"][0] == 1000.0
    # The step bends the path: path length per frame is speed / fps; along the rows it is less during the step.
    path_mm = np.hypot(np.diff(gt["distance_mm"]), np.diff(gt["lateral_mm"]))
    np.testing.assert_allclose(path_mm, 1560 / 3.6 / 4, rtol=1e-2)  # chords cut the bend a little
    assert gt["lateral_mm"][-1] == pytest.approx(40.0) and gt["heading_deg"].max() > 1.0
    with open(result.out_dir / "plants.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["id", "x_field_mm", "y_field_mm", "kind", "stage", "height_mm", "missing"]
    assert {r[3] for r in rows[1:]} == {"maize", "weed"} and {r[4] for r in rows[1:] if r[3] == "maize"} == {"V4"}
    with pytest.raises(InputError, match="already exists"):
        _tiny_drive(tmp_path, CAMERA, traj)
