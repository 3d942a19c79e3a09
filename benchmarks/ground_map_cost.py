"""What the ground map costs per frame: the calibrated classical pipeline without it and with it (turned by the
plants two frames both saw, what ``cropline offset --calib … --speed-kmh …`` does), on the same frames.

The two pipelines run interleaved frame by frame in one thread (the order alternates), so a machine whose speed
moves affects both alike; thread CPU time per frame, the first 10 frames of each drive left out (start-up).

    python benchmarks/ground_map_cost.py runs/bench_curved/d435_straight_5kmh_h150 runs/bench_curved/b800_R200_5kmh_h150

A drive folder is what ``cropline synth video`` or ``benchmarks/rows_curved.py`` writes (``drive.mp4``,
``camera.yaml``, ``ground_truth.csv``, ``drive.json`` for the speed).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from cropline.detect.classical import ClassicalDetector
from cropline.geometry import load_camera_file
from cropline.offset.pipeline import OffsetPipeline, PipelineConfig
from cropline.rows.ground_map import DEFAULT_LENGTH_MM
from cropline.sources import open_source
from cropline.synth.drive import read_ground_truth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("drives", type=Path, nargs="+")
    ap.add_argument("--map-m", type=float, default=DEFAULT_LENGTH_MM / 1000.0,
                    help="the map's length (cropline offset --ground-map-m; default: its default)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    times: dict[str, list[float]] = {"no map": [], "map (plants)": []}
    for drive in args.drives:
        cam = load_camera_file(drive / "camera.yaml")
        gt = read_ground_truth(drive / "ground_truth.csv")
        speed = json.loads((drive / "drive.json").read_text())["drive"]["speed_kmh"] / 3.6
        base = PipelineConfig(speed_mps=speed, implement_xy_tractor_mm=tuple(cam.implement_xy_tractor_mm))
        pipes = {"no map": OffsetPipeline(ClassicalDetector(), cam.model(), base),
                 "map (plants)": OffsetPipeline(ClassicalDetector(), cam.model(), PipelineConfig(
                     speed_mps=speed, implement_xy_tractor_mm=base.implement_xy_tractor_mm,
                     ground_map_mm=args.map_m * 1000.0, ground_map_yaw="points"))}
        source = open_source(str(drive / "drive.mp4"))
        for frame in source:
            i = frame.index
            for name in (list(pipes) if i % 2 == 0 else list(pipes)[::-1]):
                t0 = time.thread_time()
                pipes[name].process(frame.image_bgr, float(gt["time_s"][i]), i)
                if i >= 10:
                    times[name].append((time.thread_time() - t0) * 1000.0)
        source.close()
    for name, values in times.items():
        v = np.array(values)
        print(f"{name:13s} p50 {np.percentile(v, 50):6.2f}  p99 {np.percentile(v, 99):6.2f}  mean {v.mean():6.2f} ms "
              f"({len(v)} frames)")
    a, b = (np.array(v) for v in times.values())
    print(f"map / no map: p50 {np.median(b) / np.median(a):.2f}x, mean {b.mean() / a.mean():.2f}x")


if __name__ == "__main__":
    main()
