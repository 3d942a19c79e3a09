"""Accuracy of the mount self-calibration (``cropline calibrate mount --from-video``) over random mounts.

For each of ``--cases`` random cameras and mounts (height 1.2–3 m, pitch 15–60°, roll ±3°, yaw ±5°, rows
450–900 mm apart, radial distortion, 320×240), a short drive is rendered with exact truth and the mount is
estimated by the row method, by pycolmap (when installed and ``--colmap``), and by their inverse-variance
combination. Reported: median and worst absolute error of pitch, roll, yaw (deg) and height (mm, %), next to the
median reported uncertainty and the share of errors within 2σ (coverage). Then the offset RMSE of
``cropline offset`` against the ground truth with the self-calibrated camera file and with the true one.

The drift test renders two drives of one field with the pitch 1.5° apart (the hitch raised), concatenates their
frames, runs :class:`~cropline.calib.selfcal.MountCheck` over them as ``cropline offset --check-mount`` does,
and reports the frame at which the drift is flagged.

The tractor weaves along a sine whose period is the drive's length, so that its mean heading is 0: yaw relative
to the rows is only observable on average over such a stretch (see :mod:`cropline.calib.selfcal`).

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/selfcal_accuracy.py --cases 12 --out runs/selfcal_bench
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from cropline.calib.selfcal import (
    PARAMS,
    MountCheck,
    MountCheckConfig,
    combine_estimates,
    estimate_metadata,
    estimate_mount_from_video,
    judge_mount,
)
from cropline.geometry import CameraFile, CameraIntrinsics, CameraMount, save_camera_file
from cropline.synth.drive import DriveSpec, read_ground_truth, render_drive
from cropline.synth.field import FieldSpec
from cropline.synth.texture import TextureSpec
from cropline.synth.trajectory import TrajectorySpec

W, H = 320, 240


def random_case(rng: np.random.Generator) -> tuple[CameraFile, float]:
    """A random camera (focal 220–320 px, barrel distortion) and mount that sees the ground, and a row spacing."""
    while True:
        f = rng.uniform(220, 320)
        intr = CameraIntrinsics.from_pinhole(f, f * rng.uniform(0.98, 1.02), W / 2 + rng.uniform(-6, 6),
                                             H / 2 + rng.uniform(-6, 6), W, H,
                                             (rng.uniform(-0.2, 0.0), rng.uniform(0.0, 0.05), 0.0, 0.0, 0.0))
        mount = CameraMount(rng.uniform(1200, 3000), rng.uniform(15, 60), rng.uniform(-3, 3), rng.uniform(-5, 5))
        cam = CameraFile(intr, mount, camera_name="bench")
        if cam.model().sees_ground():
            return cam, float(rng.choice([450.0, 500.0, 600.0, 750.0, 762.0, 900.0]))


def drive_spec(spacing_mm: float, seed: int, duration_s: float = 4.0, fps: float = 10.0) -> DriveSpec:
    speed_kmh = 3.6
    length_m = speed_kmh / 3.6 * duration_s
    traj = TrajectorySpec(kinds=("sine",), amplitude_mm=40.0, period_m=length_m, initial_mm=20.0)
    return DriveSpec(speed_kmh=speed_kmh, fps=fps, duration_s=duration_s, trajectory=traj, seed=seed,
                     field=FieldSpec(row_spacing_mm=spacing_mm, texture=TextureSpec(texel_mm=6.0), seed=seed,
                                     weeds_per_m2=2.0, missing_rate=0.1))


def offset_rmse(video: Path, camera_path: Path, gt_csv: Path, spacing_mm: float, out: Path) -> float:
    from cropline.detect.classical import ClassicalDetector
    from cropline.geometry import load_camera_file
    from cropline.offset.pipeline import PipelineConfig
    from cropline.offset.run import calibrated_pipeline, run_offset
    from cropline.rows.fit import RowFitConfig
    from cropline.sources import open_source

    cam = load_camera_file(camera_path)
    cfg = PipelineConfig(row=RowFitConfig(row_spacing_mm=spacing_mm))
    run_offset(open_source(str(video)), calibrated_pipeline(cam, ClassicalDetector(), cfg), out, force=True,
               write_video=False, progress=False)
    import csv

    with open(out / "offsets.csv", newline="") as fh:
        rows = {int(r["frame"]): r for r in csv.DictReader(fh)}
    gt = read_ground_truth(gt_csv)
    err = [float(rows[int(k)]["offset_mm"]) - o for k, o in zip(gt["frame"], gt["offset_mm"], strict=True)
           if int(k) in rows and rows[int(k)]["offset_mm"] not in ("", None)]
    return float(np.sqrt(np.mean(np.square(err)))) if err else math.nan


def errors(est, truth: CameraMount) -> dict[str, float]:
    return {p: float(getattr(est.mount, p) - getattr(truth, p)) for p in PARAMS}


def summarise(name: str, errs: list[dict], stds: list[dict], truths: list[CameraMount]) -> dict:
    out = {}
    print(f"\n{name}: {len(errs)} cases")
    print(f"  {'param':10s} {'median |err|':>13s} {'worst |err|':>12s} {'median σ':>10s} {'within 2σ':>10s}")
    for p in PARAMS:
        e = np.abs([x[p] for x in errs])
        s = np.array([x[p] for x in stds])
        cover = float(np.mean(e <= 2 * s)) if len(e) else math.nan
        row = {"median_abs_err": float(np.median(e)), "worst_abs_err": float(e.max()),
               "median_std": float(np.median(s)), "coverage_2sigma": cover}
        if p == "height_mm":
            rel = e / np.array([t.height_mm for t in truths])
            row.update(median_abs_err_pct=float(100 * np.median(rel)), worst_abs_err_pct=float(100 * rel.max()))
        out[p] = row
        unit = "mm" if p == "height_mm" else "deg"
        extra = f"  ({row['median_abs_err_pct']:.2f} % / {row['worst_abs_err_pct']:.2f} %)" if p == "height_mm" else ""
        print(f"  {p:10s} {row['median_abs_err']:10.3f} {unit:3s}{row['worst_abs_err']:9.3f} {unit:3s}"
              f"{row['median_std']:7.3f} {unit:3s}{cover:9.0%}{extra}")
    return out


def drift_test(out: Path, seed: int = 5, change_deg: float = 1.5) -> dict:
    """Two drives of one field, pitch 30° then 31.5°, frames concatenated; the frame the check flags."""
    import cv2

    from cropline.detect.classical import ClassicalDetector
    from cropline.geometry import load_camera_file
    from cropline.offset.pipeline import PipelineConfig
    from cropline.offset.run import calibrated_pipeline, run_offset
    from cropline.rows.fit import RowFitConfig
    from cropline.sources import ImageFolderSource

    intr = CameraIntrinsics.from_pinhole(270, 268, 160, 120, W, H, (-0.1, 0.02, 0, 0, 0))
    before = CameraFile(intr, CameraMount(2200, 30.0, 0.5, 1.0), camera_name="before")
    after = CameraFile(intr, CameraMount(2200, 30.0 + change_deg, 0.5, 1.0), camera_name="after")
    frames_dir = out / "drift_frames"
    shutil.rmtree(frames_dir, ignore_errors=True)
    frames_dir.mkdir(parents=True)
    n = 0
    half = None
    for k, cam in enumerate((before, after)):
        spec = drive_spec(600.0, seed, duration_s=12.0, fps=10.0)
        spec = DriveSpec(**{**spec.__dict__, "start_mm": k * 12_000.0})
        d = out / f"drift_{k}"
        render_drive(spec, cam, d, force=True, progress=False, write_boxes=False)
        cap = cv2.VideoCapture(str(d / "drive.mp4"))
        while True:
            ok, img = cap.read()
            if not ok:
                break
            cv2.imwrite(str(frames_dir / f"f{n:05d}.png"), img)
            n += 1
        cap.release()
        if k == 0:
            half = n
    cal = out / "drift_camera.yaml"
    save_camera_file(before, cal, force=True)
    # 10 fps here: every 5th frame is the default's every 15th at 30 fps (2 observations a second)
    check = MountCheck(600.0, {"pitch_deg": 0.1, "roll_deg": 0.1, "height_mm": 20.0}, MountCheckConfig(every=5))
    run_offset(ImageFolderSource(frames_dir, fps=10.0),
               calibrated_pipeline(load_camera_file(cal), ClassicalDetector(),
                                   PipelineConfig(row=RowFitConfig(row_spacing_mm=600.0))),
               out / "drift_run", force=True, write_video=False, progress=False, observers=[check])
    res = {"frames": n, "pitch_change_at_frame": half, "flagged_frame": check.flagged_frame,
           "drift": check.flag_text, "estimates": [
               {"frame": r["frame"], "pitch_deg": r["pitch_deg"], "drift": r["drift"]} for r in check.records]}
    print(f"\ndrift test: pitch +{change_deg}° at frame {half} of {n}; flagged at frame {check.flagged_frame} "
          f"({check.flag_text or 'not flagged'})")
    for r in check.records:
        print(f"  frame {r['frame']:4d}: pitch {r['pitch_deg']:.2f}° {'DRIFT' if r['drift'] else ''}")
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=12)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", type=Path, default=Path("runs/selfcal_bench"))
    ap.add_argument("--colmap", action="store_true", help="Also run the pycolmap path (slow: ~1 min a case).")
    ap.add_argument("--no-offset", action="store_true", help="Skip the offset RMSE runs.")
    ap.add_argument("--no-drift", action="store_true", help="Skip the drift test.")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    results = {"rows": [], "colmap": [], "combined": []}
    table = []
    for i in range(args.cases):
        cam, spacing = random_case(rng)
        case = args.out / f"case{i:02d}"
        t0 = time.perf_counter()
        render_drive(drive_spec(spacing, args.seed + i), cam, case, force=True, progress=False, write_boxes=False)
        t1 = time.perf_counter()
        est = estimate_mount_from_video(case / "drive.mp4", cam.intrinsics, spacing, every=1, max_frames=40)
        t2 = time.perf_counter()
        row = {"case": i, "truth": {p: getattr(cam.mount, p) for p in PARAMS}, "spacing_mm": spacing,
               "focal_px": cam.intrinsics.fx, "rows": {"est": est.values(), "std": est.std, "err": errors(est, cam.mount),
                                                       "time_s": t2 - t1, "frames": len(est.frames_used)}}
        results["rows"].append((errors(est, cam.mount), est.std, cam.mount))
        final = est
        if args.colmap:
            try:
                from cropline.calib.colmap import estimate_mount_colmap

                t3 = time.perf_counter()
                try:
                    cest = estimate_mount_colmap(case / "drive.mp4", spacing, intrinsics=cam.intrinsics, every=2,
                                                 max_frames=20, work_dir=case / "colmap")
                except RuntimeError:  # bent or no model: half the gap, as `calibrate mount --from-video` does
                    cest = estimate_mount_colmap(case / "drive.mp4", spacing, intrinsics=cam.intrinsics, every=1,
                                                 max_frames=30, work_dir=case / "colmap")
                row["colmap"] = {"est": cest.values(), "std": cest.std, "err": errors(cest, cam.mount),
                                 "time_s": time.perf_counter() - t3}
                results["colmap"].append((errors(cest, cam.mount), cest.std, cam.mount))
                final = combine_estimates(est, cest)
                results["combined"].append((errors(final, cam.mount), final.std, cam.mount))
            except Exception as exc:  # noqa: BLE001 - report and go on
                row["colmap"] = {"error": f"{type(exc).__name__}: {exc}"}
                print(f"  case {i}: colmap failed: {exc}", file=sys.stderr)
        verdict = judge_mount(final)
        row["verdict"] = verdict.level
        if not args.no_offset:
            selfcal_path = case / "selfcal.yaml"
            meta = estimate_metadata(final, verdict, str(case / "drive.mp4"))
            save_camera_file(CameraFile(cam.intrinsics, final.mount, metadata=meta), selfcal_path, force=True)
            row["offset_rmse_true_mm"] = offset_rmse(case / "drive.mp4", case / "camera.yaml",
                                                     case / "ground_truth.csv", spacing, case / "run_true")
            row["offset_rmse_selfcal_mm"] = offset_rmse(case / "drive.mp4", selfcal_path, case / "ground_truth.csv",
                                                        spacing, case / "run_selfcal")
        table.append(row)
        e = row["rows"]["err"]
        print(f"case {i:2d}: h {cam.mount.height_mm:6.0f} p {cam.mount.pitch_deg:5.1f} r {cam.mount.roll_deg:+5.2f} "
              f"y {cam.mount.yaw_deg:+5.2f} S {spacing:4.0f} | rows err h {e['height_mm']:+6.1f} p {e['pitch_deg']:+.3f} "
              f"r {e['roll_deg']:+.3f} y {e['yaw_deg']:+.3f} | {verdict.level}"
              + (f" | offset RMSE true {row['offset_rmse_true_mm']:.1f} self {row['offset_rmse_selfcal_mm']:.1f} mm"
                 if "offset_rmse_true_mm" in row else "")
              + f" | render {t1 - t0:.1f}s est {t2 - t1:.1f}s", flush=True)
    summary = {}
    for name, rows in results.items():
        if rows:
            summary[name] = summarise(name, [r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows])
    if not args.no_offset:
        t = np.array([r["offset_rmse_true_mm"] for r in table])
        s = np.array([r["offset_rmse_selfcal_mm"] for r in table])
        summary["offset_rmse_mm"] = {"true_median": float(np.nanmedian(t)), "selfcal_median": float(np.nanmedian(s)),
                                     "true_worst": float(np.nanmax(t)), "selfcal_worst": float(np.nanmax(s))}
        print(f"\noffset RMSE (cropline offset vs ground truth): true file median {np.nanmedian(t):.1f} mm "
              f"(worst {np.nanmax(t):.1f}), self-calibrated median {np.nanmedian(s):.1f} mm (worst {np.nanmax(s):.1f})")
    if not args.no_drift:
        summary["drift"] = drift_test(args.out)
    with open(args.out / "selfcal_accuracy.json", "w") as fh:
        json.dump({"cases": table, "summary": summary}, fh, indent=2, default=float)
    print(f"\nwrote {args.out / 'selfcal_accuracy.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
