"""Offset accuracy on synthetic drives at the paper's speeds (and faster), classical detector, ground-plane fit.

For each speed: render a drive (the paper's D435 mount, 600 mm rows, 300 mm plants, 10 % missing plants, weeds,
a wandering tractor), run ``cropline offset`` on the mp4 (so compression artefacts are in), and score the
filtered offset, the raw per-frame measurement and the paper's image-space Eq. 7–10 against the ground truth.

    python benchmarks/offset_accuracy.py --out runs/bench_accuracy            # 0.63 1.56 2.25 10 km/h, 8 s each
    python benchmarks/offset_accuracy.py --speeds 1.56 --duration-s 4         # quick look
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cropline.detect.classical import ClassicalDetector
from cropline.eval.offset_eval import evaluate_offset
from cropline.geometry import load_camera_file
from cropline.offset.pipeline import PipelineConfig
from cropline.offset.run import calibrated_pipeline, run_offset
from cropline.sources import open_source
from cropline.synth.drive import DriveSpec, render_drive
from cropline.synth.field import FieldSpec
from cropline.synth.trajectory import TrajectorySpec

CAMERA = Path(__file__).resolve().parents[1] / "calibration" / "d435_paper.yaml"


def run_speed(speed_kmh: float, duration_s: float, out: Path, seed: int, fit: str, exposure_ms: float) -> dict:
    spec = DriveSpec(speed_kmh=speed_kmh, duration_s=duration_s, fps=30.0, seed=seed, exposure_ms=exposure_ms,
                     trajectory=TrajectorySpec(kinds=("constant", "sine", "random_walk"), initial_mm=50.0,
                                               amplitude_mm=60.0, period_m=max(6.0, speed_kmh / 3.6 * duration_s / 1.5),
                                               walk_mm_per_sqrt_m=20.0),
                     field=FieldSpec(missing_rate=0.1, weeds_per_m2=2.0, seed=seed))
    drive_dir, run_dir = out / f"drive_{speed_kmh:g}kmh", out / f"run_{speed_kmh:g}kmh_{fit}"
    render_drive(spec, CAMERA, drive_dir, force=True, progress=False)
    cam = load_camera_file(drive_dir / "camera.yaml")
    config = PipelineConfig(fit_method=fit, speed_mps=speed_kmh / 3.6)
    summary = run_offset(open_source(str(drive_dir / "drive.mp4")), calibrated_pipeline(cam, ClassicalDetector(), config),
                         run_dir, force=True, write_video=False, progress=False,
                         ground_truth_csv=drive_dir / "ground_truth.csv")
    gt = drive_dir / "ground_truth.csv"
    ours = evaluate_offset(run_dir / "offsets.csv", gt)
    raw = evaluate_offset(run_dir / "offsets.csv", gt, offset_column="raw_offset_mm", heading_column="raw_heading_deg")
    paper = evaluate_offset(run_dir / "offsets.csv", gt, offset_column="paper_offset_mm")
    return {"speed_kmh": speed_kmh, "frames": ours.frames_joined, "distance_m": speed_kmh / 3.6 * duration_s,
            "filtered": ours.to_dict(), "raw": raw.to_dict(), "paper": paper.to_dict(),
            "latency_ms": summary.latency_ms}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", type=float, nargs="+", default=[0.63, 1.56, 2.25, 10.0])
    ap.add_argument("--duration-s", type=float, default=8.0)
    ap.add_argument("--fit", default="joint")
    ap.add_argument("--exposure-ms", type=float, default=2.0, help="motion blur: exposure time")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("runs/bench_accuracy"))
    args = ap.parse_args()
    rows = [run_speed(v, args.duration_s, args.out, args.seed + i, args.fit, args.exposure_ms)
            for i, v in enumerate(args.speeds)]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "accuracy.json").write_text(json.dumps(rows, indent=2))
    print(f"fit {args.fit}, {args.duration_s:g} s per speed, 30 fps, exposure {args.exposure_ms:g} ms, "
          "weeds 2/m², 10 % missing")
    print("| speed km/h | frames | offset RMSE mm (filtered / raw / paper) | p95 mm | max mm | heading RMSE deg | lost frames |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        f, w, p = r["filtered"], r["raw"], r["paper"]
        print(f"| {r['speed_kmh']:g} | {r['frames']} | {f['offset_mm']['rmse']:.1f} / {w['offset_mm']['rmse']:.1f} / "
              f"{p['offset_mm']['rmse']:.0f} | {f['offset_mm']['p95_abs']:.1f} | {f['offset_mm']['max_abs']:.1f} | "
              f"{f['heading_deg']['rmse']:.3f} | {f['lost_row_frames']} |")


if __name__ == "__main__":
    main()
