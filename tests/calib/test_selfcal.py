"""Mount self-calibration from a drive (cropline.calib.selfcal, cropline.calib.colmap): synthetic drives with exact
truth, rendered small (320×240, 3 s at 10 fps) with several cameras, lens distortions, mounts and row spacings."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from cropline.calib.selfcal import (
    PARAMS,
    MountCheck,
    MountCheckConfig,
    MountEstimate,
    calibration_std_from_metadata,
    combine_estimates,
    estimate_metadata,
    estimate_mount_from_video,
    judge_mount,
    observe_video,
)
from cropline.cli import cli
from cropline.geometry import CameraFile, CameraIntrinsics, CameraMount, load_camera_file
from cropline.synth.drive import DriveSpec, render_drive
from cropline.synth.field import FieldSpec
from cropline.synth.texture import TextureSpec
from cropline.synth.trajectory import TrajectorySpec

# (focal px, distortion k1 k2, mount (height, pitch, roll, yaw), row spacing mm, growth stage)
CASES = {
    "mid": (260.0, (-0.10, 0.02), (2000.0, 35.0, 1.5, 2.0), 750.0, "V4"),
    "low_steep": (300.0, (-0.15, 0.03), (1300.0, 55.0, -2.5, -4.0), 450.0, "V2"),
    "high_flat": (230.0, (-0.05, 0.0), (2900.0, 20.0, 2.8, 4.5), 900.0, "V4"),
}
#: the issue's aims: pitch and roll within 0.3°, height within 1.5 %; yaw (relative to the rows, from the mean row
#: direction of 30 frames of a weaving tractor) within 0.8°
TOL = {"pitch_deg": 0.3, "roll_deg": 0.3, "yaw_deg": 0.8, "height_frac": 0.015}
#: a close, steep view (1.3 m, 55°) sees three rows only: pitch and roll are less determined there (and say so)
LOOSE = {"low_steep": 0.6}


def _camera(name: str) -> tuple[CameraFile, float]:
    f, (k1, k2), mount, spacing, _stage = CASES[name]
    intr = CameraIntrinsics.from_pinhole(f, f * 1.01, 161.0, 118.0, 320, 240, (k1, k2, 0.0, 0.0, 0.0))
    return CameraFile(intr, CameraMount(*mount), camera_name=name), spacing


def _drive(name: str, out, duration_s: float = 3.0, seed: int = 3):
    cam, spacing = _camera(name)
    length_m = duration_s  # 3.6 km/h
    # a sine over exactly the drive: mean heading 0, so yaw relative to the rows is observable on average
    traj = TrajectorySpec(kinds=("sine",), amplitude_mm=30.0, period_m=length_m, initial_mm=25.0)
    spec = DriveSpec(speed_kmh=3.6, fps=10.0, duration_s=duration_s, trajectory=traj, seed=seed,
                     field=FieldSpec(row_spacing_mm=spacing, texture=TextureSpec(texel_mm=6.0), seed=seed,
                                     weeds_per_m2=2.0, missing_rate=0.1, stage=CASES[name][4]))
    render_drive(spec, cam, out, progress=False, write_boxes=False)
    return cam, spacing


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    root = tmp_path_factory.mktemp("selfcal")
    return {name: (root / name, *_drive(name, root / name)) for name in CASES}


def _check(est: MountEstimate, truth: CameraMount, label: str) -> None:
    for p in PARAMS:
        err = getattr(est.mount, p) - getattr(truth, p)
        tol = TOL["height_frac"] * truth.height_mm if p == "height_mm" else TOL[p]
        if p in ("pitch_deg", "roll_deg") and label in LOOSE:
            tol = LOOSE[label]
        assert abs(err) <= tol, f"{label}: {p} off by {err:+.3f} (tolerance {tol:.3f}); {est.line()}"
        # the reported uncertainty covers the error (3 sigma)
        assert abs(err) <= 3 * est.std[p], f"{label}: {p} error {err:+.3f} beyond 3 x its std {est.std[p]:.3f}"
        if p != "yaw_deg" and label not in LOOSE:  # yaw's std honestly includes the weaving tractor's heading (its mean is assumed 0)
            assert est.std[p] < tol, f"{label}: {p} std {est.std[p]:.3f} is not below the tolerance"


@pytest.mark.parametrize("name", list(CASES))
def test_row_method_recovers_the_mount(drives, name):
    folder, cam, spacing = drives[name]
    est = estimate_mount_from_video(folder / "drive.mp4", cam.intrinsics, spacing, every=1, max_frames=30)
    _check(est, cam.mount, name)
    assert len(est.frames_used) >= 20 and est.rms_px < 4.0
    assert est.mount.lateral_mm == 0.0 and est.mount.forward_mm == 0.0  # not observable: kept
    assert any("mean heading" in n for n in est.notes)
    assert judge_mount(est).level == ("acceptable" if name in LOOSE else "good")


def test_wrong_row_spacing_scales_the_height(drives):
    folder, cam, spacing = drives["mid"]
    obs_est = estimate_mount_from_video(folder / "drive.mp4", cam.intrinsics, spacing * 1.1, every=2, max_frames=15)
    # the height scales with the spacing (the plant plane's offset does not): ~10 % too high, angles unchanged
    assert obs_est.mount.height_mm == pytest.approx(cam.mount.height_mm * 1.1, rel=0.03)
    assert abs(obs_est.mount.pitch_deg - cam.mount.pitch_deg) < 0.4


def test_headland_and_bare_frames_are_rejected(drives, tmp_path):
    import cv2

    from cropline.calib.selfcal import estimate_mount_from_rows, observations_from_frames, read_video_frames

    folder, cam, spacing = drives["mid"]
    frames = list(read_video_frames(folder / "drive.mp4", every=2, max_frames=14))
    soil = np.full_like(frames[0][1], (60, 90, 120))  # bare soil: no plants
    noisy = frames[3][1].copy()
    rng = np.random.default_rng(0)
    for _ in range(300):  # a weed patch: green blobs everywhere
        u, v = int(rng.integers(0, 320)), int(rng.integers(120, 240))
        cv2.circle(noisy, (u, v), 4, (40, 160, 40), -1)
    frames = frames + [(900, soil), (901, noisy), (902, noisy)]
    obs = observations_from_frames(frames)
    est = estimate_mount_from_rows(cam.intrinsics, spacing, obs)
    assert 900 in est.frames_rejected and {901, 902} <= set(est.frames_rejected)
    assert abs(est.mount.pitch_deg - cam.mount.pitch_deg) < 0.4
    assert all(est.rejected_reasons[i] for i in est.frames_rejected)


def test_combination_and_verdict():
    m = CameraMount(2000, 30, 1, 2)
    a = MountEstimate(m, {"height_mm": 20.0, "pitch_deg": 0.1, "roll_deg": 0.1, "yaw_deg": 0.2}, "rows",
                      tuple(range(30)), rms_px=1.0)
    b = MountEstimate(CameraMount(2040, 30.2, 1, 2), {"height_mm": 20.0, "pitch_deg": 0.1, "roll_deg": 0.1,
                                                      "yaw_deg": 0.2}, "colmap", tuple(range(12)), rms_px=0.3)
    c = combine_estimates(a, b)
    assert c.mount.height_mm == pytest.approx(2020) and c.mount.pitch_deg == pytest.approx(30.1)
    assert c.std["height_mm"] == pytest.approx(20 / math.sqrt(2))
    assert c.extra["disagreement_sigma"]["height_mm"] == pytest.approx(40 / math.hypot(20, 20))
    assert judge_mount(a).level == "good"
    far = MountEstimate(CameraMount(2400, 33, 1, 2), b.std, "colmap", tuple(range(12)))
    assert judge_mount(combine_estimates(a, far)).level == "redo"  # 14 sigma apart: one of them is wrong
    loose = MountEstimate(m, {**a.std, "pitch_deg": 2.0}, "rows", tuple(range(30)), rms_px=1.0)
    assert judge_mount(loose).level == "redo"
    meta = estimate_metadata(c, judge_mount(c), "drive.mp4")
    assert calibration_std_from_metadata(meta)["pitch_deg"] == pytest.approx(c.std["pitch_deg"], abs=1e-3)


def test_cli_writes_the_camera_file(drives, tmp_path):
    folder, cam, spacing = drives["high_flat"]
    intr_only = tmp_path / "intrinsics.yaml"
    from cropline.geometry import save_camera_file

    save_camera_file(CameraFile(cam.intrinsics, camera_name="c"), intr_only)
    out = tmp_path / "selfcal.yaml"
    res = CliRunner().invoke(cli, ["calibrate", "mount", "--from-video", str(folder / "drive.mp4"), "--calib",
                                    str(intr_only), "--row-spacing-mm", str(spacing), "--no-colmap", "--every", "1",
                                    "--frames", "30", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    assert "pitch" in res.output and "±" in res.output and "verdict GOOD" in res.output
    got = load_camera_file(out)
    assert abs(got.mount.pitch_deg - cam.mount.pitch_deg) < TOL["pitch_deg"]
    assert "self-calibrated" in got.metadata["notes"] and got.metadata["verdict"].startswith("GOOD")
    assert calibration_std_from_metadata(got.metadata)["height_mm"] > 0
    res = CliRunner().invoke(cli, ["calibrate", "mount", "--from-video", str(folder / "drive.mp4"), "--calib",
                                    str(intr_only), "--out", str(tmp_path / "x.yaml")])
    assert res.exit_code == 2 and "--row-spacing-mm" in res.output


def test_mount_check_flags_a_changed_pitch(drives, tmp_path):
    """The calibrated file says pitch 1.5° lower than the camera really is (the hitch was raised)."""
    from dataclasses import replace

    from cropline.detect.classical import ClassicalDetector
    from cropline.geometry import save_camera_file
    from cropline.offset.pipeline import PipelineConfig
    from cropline.offset.run import calibrated_pipeline, run_offset
    from cropline.rows.fit import RowFitConfig
    from cropline.sources import open_source

    folder, cam, spacing = drives["mid"]
    stale = replace(cam, mount=replace(cam.mount, pitch_deg=cam.mount.pitch_deg - 1.5))
    check = MountCheck(spacing, {"pitch_deg": 0.1, "roll_deg": 0.1, "height_mm": 20.0},
                       MountCheckConfig(every=2, window=6, estimate_every=3))
    summary = run_offset(open_source(str(folder / "drive.mp4")),
                         calibrated_pipeline(stale, ClassicalDetector(),
                                             PipelineConfig(row=RowFitConfig(row_spacing_mm=spacing))),
                         tmp_path / "run", write_video=False, progress=False, observers=[check])
    mc = summary.extra["mount_check"]
    assert mc["flagged_frame"] is not None and "pitch" in mc["drift"]
    assert any("mount check" in w for w in summary.warnings)
    assert (tmp_path / "run" / "mount_check.csv").read_text().count("\n") >= 3
    assert abs(mc["last"]["pitch_deg"] - cam.mount.pitch_deg) < 0.4
    # with the right calibration: no warning
    ok = MountCheck(spacing, {"pitch_deg": 0.1, "roll_deg": 0.1, "height_mm": 20.0},
                    MountCheckConfig(every=2, window=6, estimate_every=3))
    save_camera_file(cam, tmp_path / "cam.yaml")
    summary = run_offset(open_source(str(folder / "drive.mp4")),
                         calibrated_pipeline(load_camera_file(tmp_path / "cam.yaml"), ClassicalDetector(),
                                             PipelineConfig(row=RowFitConfig(row_spacing_mm=spacing))),
                         tmp_path / "run_ok", write_video=False, progress=False, observers=[ok])
    assert summary.extra["mount_check"]["flagged_frame"] is None
    assert json.loads((tmp_path / "run_ok" / "summary.json").read_text())["extra"]["mount_check"]["estimates"] >= 2


def test_observe_video_progress_and_anchor(drives):
    folder, cam, spacing = drives["mid"]
    obs = observe_video(folder / "drive.mp4", every=10, max_frames=2, anchor="bottom")
    assert [o.index for o in obs] == [0, 10] and all(len(o.uv_px) > 10 for o in obs)
    assert all(np.isfinite(o.vanishing_uv_px).all() for o in obs)


def test_colmap_path(drives, tmp_path):
    pytest.importorskip("pycolmap")
    from cropline.calib.colmap import estimate_mount_colmap

    folder, cam, spacing = drives["mid"]
    est = estimate_mount_colmap(folder / "drive.mp4", spacing, intrinsics=cam.intrinsics, every=2, max_frames=10,
                                work_dir=tmp_path / "colmap")
    for p in ("pitch_deg", "roll_deg", "yaw_deg"):
        assert abs(getattr(est.mount, p) - getattr(cam.mount, p)) < 0.3, est.line()
    assert est.mount.height_mm == pytest.approx(cam.mount.height_mm, rel=0.03)
    assert est.extra["scale_source"] == "row spacing" and est.extra["reprojection_px"] < 1.0
    combined = combine_estimates(estimate_mount_from_video(folder / "drive.mp4", cam.intrinsics, spacing, every=2,
                                                           max_frames=15), est)
    assert abs(combined.mount.pitch_deg - cam.mount.pitch_deg) < 0.2
    assert judge_mount(combined).level in ("good", "acceptable")
