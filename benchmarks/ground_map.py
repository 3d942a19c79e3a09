"""The ground map (``PipelineConfig(ground_map_mm=...)``): plant points carried behind the view by odometry and a
gyro, fitted with each frame's. Offset and heading accuracy with and without it, on the same rendered drives.

Drives: those of ``benchmarks/rows_curved.py`` (rendered there, ``--out``; every folder with ``drive.mp4`` and
``ground_truth.csv`` under ``--drives`` is used, or those named by ``--only``). The yaw rate is the truth's:
the tractor's world heading, the ground truth's ``heading_deg`` (relative to the row at the implement)
plus the row tangent's angle there (``drive.json``'s row shape), differenced frame to frame (the mean rate over
each interval, as a gyro integrated between frames gives; a rate sampled at the frame instead turns each carried
point by ``ω̇·dt²/2`` a frame, 0.15° at 15 km/h on the drives' weave). A simulated MEMS
gyro error is added to it, with the simulator's defaults (:class:`cropline.sim.sim.HostConfig`): a bias of
0.002 °/s and an angle random walk of 0.001 °/s/√s. The speed is the drive's own, as in ``rows_curved.py``.
A speed error (slip) can be added with ``--speed-error`` (a fraction, e.g. 0.05).

Per drive, raw and filtered offset RMSE (mm) and heading RMSE (deg), with the map off and on. Every frame of
every drive is scored, with no warm-up dropped. The map starts empty, so the first metres cannot gain.

    python benchmarks/rows_curved.py --out runs/bench_curved --grid reduced        # render once
    python benchmarks/ground_map.py --drives runs/bench_curved --length-mm 3000
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from cropline.detect.classical import ClassicalDetector  # noqa: E402
from cropline.geometry import load_camera_file  # noqa: E402
from cropline.offset.pipeline import OffsetPipeline, PipelineConfig  # noqa: E402
from cropline.synth.curves import RowShape  # noqa: E402
from cropline.synth.drive import read_ground_truth  # noqa: E402

GYRO_BIAS_DPS, GYRO_WALK_DPS = 0.002, 0.001


def yaw_rate_dps(drive: Path, seed: int = 0) -> np.ndarray:
    """The tractor's yaw rate per frame (°/s, positive turning right) from the drive's truth, plus gyro error."""
    gt = read_ground_truth(drive / "ground_truth.csv")
    info = json.loads((drive / "drive.json").read_text())
    shape = RowShape(**info["drive"]["field"]["row_shape"])
    imp_y = float(load_camera_file(drive / "camera.yaml").implement_xy_tractor_mm[1])
    y_cross = np.asarray(gt["distance_mm"], dtype=np.float64) + imp_y
    tangent = np.degrees(np.arctan(shape.c(y_cross, 1))) if not shape.is_straight else np.zeros(len(y_cross))
    world = np.asarray(gt["heading_deg"], dtype=np.float64) + tangent
    t = np.asarray(gt["time_s"], dtype=np.float64)
    # the mean rate over the interval since the previous frame (what integrating a gyro between frames gives)
    rate = np.zeros(len(t))
    rate[1:] = np.diff(world) / np.diff(t)
    rng = np.random.default_rng(seed)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    # an angle random walk of σ °/√s is white rate noise of σ/√dt per sample
    noise = rng.normal(0.0, GYRO_WALK_DPS / math.sqrt(dt), len(t))
    return rate + GYRO_BIAS_DPS + noise


def run(drive: Path, length_mm: float, speed_error: float, margin_mm: float = 0.0) -> dict:
    cam = load_camera_file(drive / "camera.yaml")
    gt = read_ground_truth(drive / "ground_truth.csv")
    info = json.loads((drive / "drive.json").read_text())
    v = float(info["drive"]["speed_kmh"]) / 3.6
    yaw = yaw_rate_dps(drive)
    out = {}
    for name, length in (("off", 0.0), ("on", length_mm)):
        cfg = PipelineConfig(speed_mps=v * (1 + speed_error), implement_xy_tractor_mm=tuple(cam.implement_xy_tractor_mm),
                             ground_map_mm=length, ground_map_margin_mm=margin_mm)
        pipe = OffsetPipeline(ClassicalDetector(), cam.model(), cfg)
        cap = cv2.VideoCapture(str(drive / "drive.mp4"))
        raw, fil, head, fhead, mapped = [], [], [], [], []
        i = 0
        while True:
            ok, image = cap.read()
            if not ok or i >= len(gt["time_s"]):
                break
            r = pipe.process(image, float(gt["time_s"][i]), i, yaw_rate_dps=float(yaw[i]))
            m, o = r.measurement, r.output
            raw.append(m.offset_mm - gt["offset_mm"][i] if m else math.nan)
            head.append(m.heading_deg - gt["heading_deg"][i] if m else math.nan)
            fil.append(o.offset_mm - gt["offset_mm"][i])
            fhead.append(o.heading_deg - gt["heading_deg"][i])
            mapped.append(r.map_points)
            i += 1
        raw, fil, head, fhead = (np.array(a) for a in (raw, fil, head, fhead))
        both = np.isfinite(raw) & np.isfinite(fil)

        def rmse(x: np.ndarray, both: np.ndarray = both) -> float:
            return float(np.sqrt(np.mean(x[both] ** 2))) if both.any() else math.nan

        out[name] = {"raw_mm": rmse(raw), "filtered_mm": rmse(fil), "raw_heading_deg": rmse(head),
                     "filtered_heading_deg": rmse(fhead), "lost": int(np.count_nonzero(~np.isfinite(fil))),
                     "map_points_mean": float(np.mean(mapped)) if mapped else 0.0, "frames": i}
    return {"drive": drive.name, **out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drives", type=Path, required=True, help="folder of rendered drives (rows_curved.py --out)")
    ap.add_argument("--only", nargs="*", default=None, help="keep drives whose name contains any of these")
    ap.add_argument("--length-mm", type=float, default=3000.0)
    ap.add_argument("--margin-mm", type=float, default=0.0, help="PipelineConfig.ground_map_margin_mm")
    ap.add_argument("--speed-error", type=float, default=0.0, help="relative odometry error, e.g. 0.05")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    drives = sorted(p for p in args.drives.iterdir() if (p / "drive.mp4").is_file() and (p / "ground_truth.csv").is_file())
    if args.only:
        drives = [d for d in drives if any(s in d.name for s in args.only)]
    if not drives:
        sys.exit(f"no rendered drives under {args.drives}")
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
        results = list(pool.map(run, drives, [args.length_mm] * len(drives), [args.speed_error] * len(drives),
                                [args.margin_mm] * len(drives)))
    print(f"ground map {args.length_mm:g} mm behind the view (strips {args.margin_mm:g} mm beyond it), odometry error {args.speed_error:+.0%}, gyro bias "
          f"{GYRO_BIAS_DPS} °/s + walk {GYRO_WALK_DPS} °/s/√s; RMSE over every frame\n")
    print("| drive | off: raw / filtered mm | on: raw / filtered mm | off / on heading filtered ° | map points |")
    print("|---|---|---|---|---|")
    for r in results:
        a, b = r["off"], r["on"]
        print(f"| {r['drive']} | {a['raw_mm']:.1f} / {a['filtered_mm']:.1f} | {b['raw_mm']:.1f} / {b['filtered_mm']:.1f} | "
              f"{a['filtered_heading_deg']:.2f} / {b['filtered_heading_deg']:.2f} | {b['map_points_mean']:.0f} |")
    off = np.array([r["off"]["filtered_mm"] for r in results])
    on = np.array([r["on"]["filtered_mm"] for r in results])
    raw_on = np.array([r["on"]["raw_mm"] for r in results])
    print(f"\n{len(results)} drives: mean filtered RMSE {np.nanmean(off):.2f} → {np.nanmean(on):.2f} mm; better on "
          f"{int(np.sum(on < off))}, worse on {int(np.sum(on > off))}; ≤ 5 mm {int(np.sum(off <= 5))} → "
          f"{int(np.sum(on <= 5))}; with the map, filtered worse than raw on {int(np.sum(on > raw_on))}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
