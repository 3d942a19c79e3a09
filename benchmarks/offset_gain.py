"""Does the pipeline report the offset at its true size? Drives at constant offsets, the error's slope on the offset.

A bias that grows with the offset is a gain error: the controller then corrects by too little (or too much) and
the steady state sits off the row by a share of every disturbance. A sine drive cannot show it on its own (the
offset and the time move together), so each case here renders a 4-s drive at 5 km/h that holds one lateral offset
(``TrajectorySpec(kinds=("constant",))``, no heading) and runs ``cropline offset`` on its mp4 as a user would,
with the ground map (the default) and with ``--no-ground-map``. Per camera and setting: the raw offset's mean error
over each drive's last ¾, and the least-squares slope of those means on the true offset over every seed and
offset, with its standard error. A slope of −0.07 reports a 100 mm offset as 93 mm.

    python benchmarks/offset_gain.py --out runs/offset_gain [--cameras d435 b800] [--offsets -150 0 150] [--seeds 3 13]

``--reuse`` keeps the drives already rendered in ``--out`` (the way to compare a change on the same mp4s).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from look_sweep import CAMERAS, render, run_offset  # noqa: E402  (the look sweep's cameras, field and CLI run)


def settled_error_mm(run: Path, drive: Path) -> tuple[float, float]:
    """``(mean raw offset error over the last ¾ of the frames, mean true offset)``, mm."""
    truth = {r["frame"]: float(r["offset_mm"]) for r in csv.DictReader((drive / "ground_truth.csv").open())}
    rows = [r for r in csv.DictReader((run / "offsets.csv").open()) if r["raw_offset_mm"]]
    err = np.array([float(r["raw_offset_mm"]) - truth[r["frame"]] for r in rows])
    tail = err[len(err) // 4:]
    return (float(np.mean(tail)) if len(tail) else math.nan), float(np.mean(list(truth.values())))


def slope(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """``(slope, its standard error, intercept)`` of the least-squares line ``y = a + b·x``."""
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 3 or np.ptp(x) == 0:
        return math.nan, math.nan, math.nan
    a = np.column_stack((np.ones_like(x), x))
    coef = np.linalg.lstsq(a, y, rcond=None)[0]
    dof = len(x) - 2
    s2 = float(np.sum((y - a @ coef) ** 2)) / dof if dof > 0 else math.nan
    cov = s2 * np.linalg.inv(a.T @ a)
    return float(coef[1]), float(math.sqrt(cov[1, 1])), float(coef[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/offset_gain"))
    ap.add_argument("--cameras", nargs="+", default=sorted(CAMERAS), choices=sorted(CAMERAS))
    ap.add_argument("--offsets", nargs="+", type=float, default=[-150.0, -75.0, 0.0, 75.0, 150.0])
    ap.add_argument("--seeds", nargs="+", type=int, default=[3, 13])
    ap.add_argument("--duration-s", type=float, default=4.0)
    ap.add_argument("--reuse", action="store_true", help="keep drives already rendered in --out")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    from cropline.synth.trajectory import TrajectorySpec

    settings = {"map": ("_run", []), "no map": ("_run_nomap", ["--no-ground-map"])}  # (run folder suffix, options)
    results = []
    for cam in args.cameras:
        for seed in args.seeds:
            for off in args.offsets:
                drive = args.out / f"{cam}_s{seed}_{off:+.0f}"
                if not (args.reuse and (drive / "drive.mp4").is_file() and (drive / "ground_truth.csv").is_file()):
                    render(CAMERAS[cam], {}, drive, seed, args.duration_s,
                           trajectory=TrajectorySpec(kinds=("constant",), initial_mm=off))
                for name, (suffix, options) in settings.items():
                    run = drive.with_name(drive.name + suffix)
                    run_offset(drive, run, *options)
                    err, truth = settled_error_mm(run, drive)
                    results.append({"camera": cam, "seed": seed, "setting": name, "offset_mm": truth,
                                    "settled_error_mm": err})
                    print(f"{cam:<6} seed {seed:<3} {name:<7} offset {truth:+7.1f} mm: settled error {err:+6.2f} mm",
                          flush=True)
    print("\ncamera setting  slope ± s.e.  (error at offset 0)   settled errors by offset, mean over seeds")
    for cam in args.cameras:
        for name in settings:
            sel = [r for r in results if r["camera"] == cam and r["setting"] == name]
            x = np.array([r["offset_mm"] for r in sel])
            y = np.array([r["settled_error_mm"] for r in sel])
            b, se, a = slope(x, y)
            by = "  ".join(f"{o:+.0f}: {np.nanmean([r['settled_error_mm'] for r in sel if abs(r['offset_mm'] - o) < 1]):+.1f}"
                           for o in args.offsets)
            print(f"{cam:<6} {name:<7} {b:+.3f} ± {se:.3f}  ({a:+.1f} mm)   {by}")
    from cropline.fileio import atomic_open

    with atomic_open(args.out / "offset_gain.json") as fh:
        fh.write(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out / 'offset_gain.json'}")


if __name__ == "__main__":
    main()
