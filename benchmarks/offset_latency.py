"""Per-stage latency of the classical offset pipeline at 640×480 on this machine, fit methods side by side.

Frames are rendered once (synthetic drive, the paper's mount) and every configuration runs over the same frames
in the same process, interleaved round by round, so the ratios are fair even on a noisy shared machine.
Absolute milliseconds depend on the machine and its load; the ratios are what to compare.

    python benchmarks/offset_latency.py                   # 60 frames × 3 rounds
    python benchmarks/offset_latency.py --frames 120 --rounds 5 --json runs/latency.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from cropline.detect.classical import ClassicalDetector
from cropline.geometry import load_camera_file
from cropline.offset.pipeline import STAGES, OffsetPipeline, PipelineConfig
from cropline.rows.fit import FIT_METHODS
from cropline.synth.drive import DriveSpec, drive_poses
from cropline.synth.field import FieldSpec, scene_for_drive

CAMERA = Path(__file__).resolve().parents[1] / "calibration" / "d435_paper.yaml"


def render_frames(n: int, seed: int) -> list[np.ndarray]:
    cam = load_camera_file(CAMERA)
    spec = DriveSpec(speed_kmh=1.56, duration_s=n / 30.0, fps=30.0, seed=seed,
                     field=FieldSpec(missing_rate=0.1, weeds_per_m2=2.0, seed=seed))
    poses = drive_poses(spec)
    scene = scene_for_drive(spec.field, cam.model(), float(poses.track.distance_mm.max()))
    tr = poses.track
    return [scene.render(float(tr.lateral_mm[i]), float(tr.distance_mm[i]), float(tr.heading_deg[i])).image_bgr
            for i in range(len(poses))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    model = load_camera_file(CAMERA).model()
    frames = render_frames(args.frames, args.seed)
    times: dict[str, dict[str, list[float]]] = {m: {s: [] for s in (*STAGES, "total")} for m in FIT_METHODS}
    for _ in range(args.rounds):
        for method in FIT_METHODS:  # interleaved: every method sees the same machine state
            pipe = OffsetPipeline(ClassicalDetector(), model, PipelineConfig(fit_method=method, speed_mps=0.43))
            for i, img in enumerate(frames):
                t0 = time.perf_counter()
                r = pipe.process(img, i / 30.0, i)
                total = (time.perf_counter() - t0) * 1000
                for s in STAGES:
                    times[method][s].append(r.latency_ms[s])
                times[method]["total"].append(total)
    p50 = {m: {s: float(np.median(v)) for s, v in st.items()} for m, st in times.items()}
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"{args.frames} frames 640x480 x {args.rounds} rounds; median ms per frame")
    print("| fit | detect | project | fit | filter | total | total / joint |")
    print("|---|---|---|---|---|---|---|")
    for m in FIT_METHODS:
        r = p50[m]
        print(f"| {m} | {r['detect']:.1f} | {r['project']:.2f} | {r['fit']:.2f} | {r['filter']:.2f} | "
              f"{r['total']:.1f} | {r['total'] / p50['joint']['total']:.2f} |")
    share = p50["joint"]
    print(f"joint pipeline: detection is {share['detect'] / share['total']:.0%} of the frame time, "
          f"row fit {share['fit'] / share['total']:.0%}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"p50_ms": p50, "frames": args.frames, "rounds": args.rounds}, indent=2))


if __name__ == "__main__":
    main()
