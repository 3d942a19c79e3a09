"""The main job under other looks: one thing about the field, the light or the camera changed at a time.

For each camera and look, a 4-s drive at 5 km/h (a 50 mm sine wander) is rendered and ``cropline offset`` runs on
its mp4 with the CLI's defaults (classical detector, ground plane, the ground map turned by the plants), as a
user would run it. Scored against the drive's truth:

* filtered and raw offset RMSE and the filtered p95 (mm), frames not tracking;
* **acted on**: the frames the hand-off would pass to the controller (``cropline.offset.handoff.acts_on`` with
  its defaults: ``tracking``, confidence ≥ 0.2, stated offset error ≤ 25 mm), how many of them are more than
  50 mm off, their RMSE, and how many of them lie within twice their stated error (``within_2sigma``). A look the pipeline cannot
  see should show as frames not acted on, not as acted-on frames that are wrong.

Looks (``--looks``; the defaults are the renderer's): dark / bright exposure, warm / cool white balance, a low
sun behind, ahead and to the side, cloud shadows, the tractor's shadow, 8 weeds/m², growth stages V1 and V6, bare
soil, heavy straw, wet dark soil, red soil, 30 % missing plants, sensor noise 8, an 8-ms exposure (motion blur),
two wrong configurations: rows 450 and 760 mm apart run with the default ``--row-spacing-mm 600``, and the
same two spacings configured right (``rows450``, ``rows760``: ``--row-spacing-mm`` 450 and 760). Each result
also counts the frames whose rows contradicted the configured spacing (status ``scale_contradiction``).

    python benchmarks/look_sweep.py --out runs/look_sweep [--cameras d435 a1280] [--looks V1 V6 base]

``--reuse`` keeps drives already rendered in ``--out`` and only re-runs ``cropline offset`` on them: a change is
compared on the same mp4s, the previous revision checked out in a git worktree and put first on ``PYTHONPATH``
(the subprocess's ``python -m cropline`` then runs it), e.g.
``git worktree add ../old REV && PYTHONPATH=../old python benchmarks/look_sweep.py --reuse --out A``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CAMERAS = {"d435": REPO / "calibration" / "d435_paper.yaml",
           "a1280": REPO / "benchmarks" / "cameras" / "bench_a_1280x720.yaml",
           "b800": REPO / "benchmarks" / "cameras" / "bench_b_800x600.yaml",
           "c1024": REPO / "benchmarks" / "cameras" / "tune_c_1024x576.yaml"}
SPEED_KMH = 5.0


def looks() -> dict[str, dict]:
    """Each look as overrides: ``field`` (FieldSpec fields), ``lighting`` / ``texture`` (their specs' fields),
    ``drive`` (DriveSpec fields), ``cli_spacing_mm`` (the ``--row-spacing-mm`` given; default 600)."""
    return {
        "base": {},
        "dark": {"lighting": {"brightness": 0.55}},
        "bright": {"lighting": {"brightness": 1.7}},
        "warm": {"lighting": {"colour_temperature": 0.9}},
        "cool": {"lighting": {"colour_temperature": -0.9}},
        "low_sun_behind": {"lighting": {"sun_elevation_deg": 12.0, "sun_azimuth_deg": 180.0}},
        "low_sun_ahead": {"lighting": {"sun_elevation_deg": 12.0, "sun_azimuth_deg": 10.0}},
        "low_sun_side": {"lighting": {"sun_elevation_deg": 12.0, "sun_azimuth_deg": 90.0}},
        "clouds": {"lighting": {"cloud_shadow": 0.7}},
        "tractor_shadow": {"lighting": {"tractor_shadow": 0.8, "sun_elevation_deg": 30.0, "sun_azimuth_deg": 180.0}},
        "weeds8": {"field": {"weeds_per_m2": 8.0}},
        "V1": {"field": {"stage": "V1"}},
        "V6": {"field": {"stage": "V6"}},
        "bare": {"texture": {"straw_cover": 0.0}},
        "straw": {"texture": {"straw_cover": 0.95, "straw_patchiness": 0.2}},
        "wet_dark": {"texture": {"soil_rgb": (70, 58, 50), "soil_dark_rgb": (42, 35, 30)}},
        "red_soil": {"texture": {"soil_rgb": (160, 95, 70), "soil_dark_rgb": (100, 58, 42)}},
        "missing30": {"field": {"missing_rate": 0.3}},
        "noise8": {"drive": {"noise_dn": 8.0}},
        "blur8ms": {"drive": {"exposure_ms": 8.0}},
        "rows450_as_600": {"field": {"row_spacing_mm": 450.0}},
        "rows760_as_600": {"field": {"row_spacing_mm": 760.0}},
        "rows450": {"field": {"row_spacing_mm": 450.0}, "cli_spacing_mm": 450.0},
        "rows760": {"field": {"row_spacing_mm": 760.0}, "cli_spacing_mm": 760.0},
    }


def render(camera: Path, look: dict, out: Path, seed: int, duration_s: float, trajectory=None) -> None:
    """Render one drive of ``look`` at 5 km/h; ``trajectory`` (a ``TrajectorySpec``): the sweep's 50 mm sine
    wander when not given."""
    from cropline.synth.drive import DriveSpec, render_drive
    from cropline.synth.field import FieldSpec
    from cropline.synth.lighting import LightingSpec
    from cropline.synth.texture import TextureSpec
    from cropline.synth.trajectory import TrajectorySpec

    if trajectory is None:
        trajectory = TrajectorySpec(kinds=("constant", "sine"), initial_mm=40.0, amplitude_mm=50.0, period_m=6.0)
    field = FieldSpec(missing_rate=0.1, weeds_per_m2=2.0, seed=seed,
                      lighting=replace(LightingSpec(), **look.get("lighting", {})),
                      texture=replace(TextureSpec(), **look.get("texture", {})))
    field = replace(field, **look.get("field", {}))
    drive = {"exposure_ms": 2.0, **look.get("drive", {})}
    spec = DriveSpec(speed_kmh=SPEED_KMH, duration_s=duration_s, fps=30.0, seed=seed, field=field,
                     trajectory=trajectory, **drive)
    render_drive(spec, camera, out, force=True, progress=False)


def run_offset(drive: Path, run: Path, *options: str) -> None:
    """``cropline offset`` on a rendered drive's mp4, as a user runs it (its camera file, the drive's speed, no
    video), with ``options`` added."""
    subprocess.run([sys.executable, "-m", "cropline", "offset", str(drive / "drive.mp4"), "--calib",
                    str(drive / "camera.yaml"), "--speed-kmh", str(SPEED_KMH), "--out", str(run), "--force",
                    "--no-video", "--quiet", *options], check=True, capture_output=True)


def score(run: Path, drive: Path) -> dict:
    from cropline.eval.offset_eval import evaluate_offset
    from cropline.offset.handoff import HandOff, acts_on  # what the hand-off would act on, with its defaults

    truth = drive / "ground_truth.csv"
    filtered = evaluate_offset(run / "offsets.csv", truth)
    raw = evaluate_offset(run / "offsets.csv", truth, offset_column="raw_offset_mm", heading_column="raw_heading_deg")
    true_mm = {row["frame"]: float(row["offset_mm"]) for row in csv.DictReader(truth.open())}
    rows = list(csv.DictReader((run / "offsets.csv").open()))
    def num(text: str) -> float:
        return float(text) if text else math.nan

    acted_rows = [r for r in rows if r["offset_mm"] and acts_on(r["state"], num(r["confidence"]), num(r["offset_std_mm"]),
                                                              HandOff.min_confidence, HandOff.max_offset_std_mm)]
    acted = np.array([float(r["offset_mm"]) - true_mm[r["frame"]] for r in acted_rows])
    stated = np.array([float(r["offset_std_mm"]) for r in acted_rows])
    return {"frames": filtered.frames_joined, "filtered_rmse_mm": filtered.offset_mm.rmse,
            "raw_rmse_mm": raw.offset_mm.rmse, "filtered_p95_mm": filtered.offset_mm.p95_abs,
            "not_tracking": filtered.lost_row_frames, "acted_on": len(acted),
            "acted_over_50mm": int(np.sum(np.abs(acted) > 50.0)),
            "acted_rmse_mm": float(np.sqrt(np.mean(acted ** 2))) if len(acted) else math.nan,
            # is the stated error honest: the share of acted-on frames within 2σ of the truth (a Gaussian's: 95 %)
            "within_2sigma": float(np.mean(np.abs(acted) <= 2.0 * stated)) if len(acted) else math.nan,
            "scale_contradictions": sum(r["status"] == "scale_contradiction" for r in rows)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/look_sweep"))
    ap.add_argument("--cameras", nargs="+", default=["d435", "a1280"], choices=sorted(CAMERAS))
    ap.add_argument("--looks", nargs="+", default=None, help=f"default: all ({', '.join(looks())})")
    ap.add_argument("--duration-s", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--reuse", action="store_true", help="keep drives already rendered in --out")
    args = ap.parse_args()
    table = looks()
    names = args.looks or list(table)
    unknown = [n for n in names if n not in table]
    if unknown:
        raise SystemExit(f"unknown look(s): {', '.join(unknown)}; known: {', '.join(table)}")
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    print("camera look                filtered / raw RMSE  p95   not tracking  acted on (>50 mm off, RMSE)  "
          "scale contradictions  within 2σ")
    for cam in args.cameras:
        for name in names:
            drive, run = args.out / f"{cam}_{name}", args.out / f"{cam}_{name}_run"
            start = time.time()
            if not (args.reuse and (drive / "drive.mp4").is_file() and (drive / "ground_truth.csv").is_file()):
                render(CAMERAS[cam], table[name], drive, args.seed, args.duration_s)
            # the CLI as a user runs it: the defaults, including --row-spacing-mm 600 for the *_as_600 looks
            run_offset(drive, run, "--row-spacing-mm", str(table[name].get("cli_spacing_mm", 600.0)))
            res = {"camera": cam, "look": name, **score(run, drive), "seconds": round(time.time() - start, 1)}
            results.append(res)
            print(f"{cam:<6} {name:<18} {res['filtered_rmse_mm']:8.1f} / {res['raw_rmse_mm']:6.1f}  "
                  f"{res['filtered_p95_mm']:6.1f}  {res['not_tracking']:4d}  {res['acted_on']:4d} "
                  f"({res['acted_over_50mm']}, {res['acted_rmse_mm']:.1f})  {res['scale_contradictions']}  "
                  f"{100 * res['within_2sigma']:.0f} %", flush=True)
    from cropline.fileio import atomic_open

    with atomic_open(args.out / "look_sweep.json") as fh:
        fh.write(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out / 'look_sweep.json'}")


if __name__ == "__main__":
    main()
