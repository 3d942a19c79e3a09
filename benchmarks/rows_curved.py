"""Curved rows, plant heights, other cameras: offset and heading accuracy, raw and filtered, before and after.

Each case renders a short synthetic drive (``cropline.synth``: exact truth along the curve at the implement), runs
the classical detector and the ground-plane pipeline over the mp4 twice and scores both against the truth:

* ``before`` — the previous pipeline: straight rows only, the fixed Kalman filter (``FilterConfig(adaptive=False)``)
  and the plant point's height from the box shapes (``height_estimator="boxes"``);
* ``after`` — curved rows chosen by model selection, the adaptive IMM filter, the row-based height.

For each: offset RMSE and p95 of ``|error|`` (mm) and heading RMSE (deg), raw (per frame) and filtered, over the
frames where both exist; the filter's lost frames are counted. Cameras: the paper's D435 (tuning camera) and two
not used for tuning (``benchmarks/cameras/``: 1280×720 fx 900 at 1.8 m / 22° with roll 1°, yaw −1.5°, the
implement 1.5 m behind; 800×600 fx 600 at 1.2 m / 45°, the implement 0.8 m behind).

    python benchmarks/rows_curved.py --out runs/bench_curved              # every case (~15 min on 2 cores)
    python benchmarks/rows_curved.py --only straight --speeds 1.56        # a quick look
    python benchmarks/rows_curved.py --out runs/bench_curved --reuse      # re-score the rendered drives
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from cropline.detect.classical import ClassicalDetector
from cropline.geometry import load_camera_file
from cropline.offset.filter import FilterConfig
from cropline.offset.pipeline import OffsetPipeline, PipelineConfig
from cropline.rows.fit import RowFitConfig
from cropline.synth.curves import RowShape
from cropline.synth.drive import DriveSpec, read_ground_truth, render_drive
from cropline.synth.field import FieldSpec
from cropline.synth.trajectory import TrajectorySpec

ROOT = Path(__file__).resolve().parents[1]
CAMERAS = {"d435": ROOT / "calibration" / "d435_paper.yaml",
           "a1280": ROOT / "benchmarks" / "cameras" / "bench_a_1280x720.yaml",
           "b800": ROOT / "benchmarks" / "cameras" / "bench_b_800x600.yaml"}
SHAPES = {"straight": RowShape(), "R200": RowShape("arc", radius_m=200.0), "R500": RowShape("arc", radius_m=500.0),
          "R1000": RowShape("arc", radius_m=-1000.0), "S300/60": RowShape("s_curve", amplitude_mm=300.0,
                                                                          wavelength_m=60.0)}
SPEEDS = (0.63, 1.56, 2.25, 5.0, 10.0, 15.0)


@dataclass(frozen=True)
class Case:
    camera: str
    shape: str
    speed_kmh: float
    height_mm: float | None  # None: the V4 stage's own plants (about 160 mm)
    duration_s: float = 2.0
    fps: float = 15.0
    seed: int = 1

    @property
    def name(self) -> str:
        h = "V4" if self.height_mm is None else f"h{self.height_mm:g}"
        return f"{self.camera}_{self.shape.replace('/', '-')}_{self.speed_kmh:g}kmh_{h}"


def cases(speeds: tuple[float, ...]) -> list[Case]:
    out = [Case("d435", "straight", v, None) for v in speeds]
    out += [Case("d435", "R500", v, None) for v in speeds]
    out += [Case("d435", s, v, None) for s in ("R200", "R1000", "S300/60") for v in (1.56, 10.0) if v in speeds]
    out += [Case("d435", s, 1.56, h) for s in ("straight", "R500") for h in (0.0, 60.0, 150.0, 300.0)]
    out += [Case(c, s, 5.0, None) for c in ("a1280", "b800") for s in ("straight", "R500", "S300/60")]
    return out


def _stats(err: np.ndarray) -> dict:
    err = err[np.isfinite(err)]
    if not len(err):
        return {"rmse": math.nan, "p95": math.nan, "n": 0}
    return {"rmse": float(np.sqrt(np.mean(err**2))), "p95": float(np.percentile(np.abs(err), 95)), "n": len(err)}


def _run_pipeline(drive: Path, config: PipelineConfig) -> dict:
    cam = load_camera_file(drive / "camera.yaml")
    gt = read_ground_truth(drive / "ground_truth.csv")
    pipe = OffsetPipeline(ClassicalDetector(), cam.model(), config)
    cap = cv2.VideoCapture(str(drive / "drive.mp4"))
    raw_o, raw_h, fil_o, fil_h, kap, ext, hgt = ([] for _ in range(7))
    i = 0
    while True:
        ok, image = cap.read()
        if not ok:
            break
        r = pipe.process(image, float(gt["time_s"][i]), i)
        m, o = r.measurement, r.output
        raw_o.append(m.offset_mm - gt["offset_mm"][i] if m else math.nan)
        raw_h.append(m.heading_deg - gt["heading_deg"][i] if m else math.nan)
        fil_o.append(o.offset_mm - gt["offset_mm"][i])
        fil_h.append(o.heading_deg - gt["heading_deg"][i])
        kap.append(m.curvature_1pm if m else math.nan)
        ext.append(m.extrapolation_mm if m else math.nan)
        hgt.append(r.point_height_mm)
        i += 1
    raw_o, raw_h, fil_o, fil_h = (np.array(a) for a in (raw_o, raw_h, fil_o, fil_h))
    both = np.isfinite(raw_o) & np.isfinite(fil_o)
    return {"frames": i, "lost": int(np.count_nonzero(~np.isfinite(fil_o))),
            "raw_offset": _stats(raw_o[both]), "filtered_offset": _stats(fil_o[both]),
            "raw_heading": _stats(raw_h[both]), "filtered_heading": _stats(fil_h[both]),
            "curvature_1pm_mean": float(np.nanmean(kap)) if np.any(np.isfinite(kap)) else math.nan,
            "curvature_truth_1pm": float(np.mean(gt["curvature_1pm"])),
            "extrapolation_mm_max": float(np.nanmax(ext)) if np.any(np.isfinite(ext)) else math.nan,
            "point_height_mm_end": float(hgt[-1]) if hgt else math.nan}


def run_case(case: Case, out: Path, reuse: bool = False) -> dict:
    t0 = time.perf_counter()
    v = case.speed_kmh
    dist_m = v / 3.6 * case.duration_s
    spec = DriveSpec(speed_kmh=v, duration_s=case.duration_s, fps=case.fps, seed=case.seed, exposure_ms=2.0,
                     trajectory=TrajectorySpec(kinds=("constant", "sine", "random_walk"), initial_mm=50.0,
                                               amplitude_mm=60.0, period_m=max(6.0, dist_m / 1.5),
                                               walk_mm_per_sqrt_m=20.0),
                     field=FieldSpec(missing_rate=0.1, weeds_per_m2=2.0, seed=case.seed, row_shape=SHAPES[case.shape],
                                     plant_height_mm=case.height_mm))
    drive = out / case.name
    same = reuse and (drive / "drive.json").exists() and json.loads((drive / "drive.json").read_text())["drive"] == \
        json.loads(json.dumps(asdict(spec)))
    if not same:
        render_drive(spec, CAMERAS[case.camera], drive, force=True, progress=False, write_boxes=False)
    t1 = time.perf_counter()
    imp = tuple(load_camera_file(drive / "camera.yaml").implement_xy_tractor_mm)
    after = PipelineConfig(speed_mps=v / 3.6, implement_xy_tractor_mm=imp)
    before = replace(after, filter=FilterConfig(adaptive=False), height_estimator="boxes",
                     row=RowFitConfig(fit_curvature=False))
    result = {"case": asdict(case), "name": case.name, "render_s": t1 - t0,
              "before": _run_pipeline(drive, before), "after": _run_pipeline(drive, after)}
    result["process_s"] = time.perf_counter() - t1
    (out / f"{case.name}.json").write_text(json.dumps(result, indent=1))
    return result


def table(results: list[dict]) -> str:
    lines = ["| camera | rows | km/h | plants | before: raw / filtered RMSE mm | after: raw / filtered RMSE mm | "
             "after p95 raw / filtered mm | after heading RMSE raw / filtered deg | κ fit / truth 1/m | "
             "height mm | lost |", "|" + "---|" * 11]
    for r in results:
        c, b, a = r["case"], r["before"], r["after"]
        h = "V4" if c["height_mm"] is None else f"{c['height_mm']:g} mm"
        lines.append(
            f"| {c['camera']} | {c['shape']} | {c['speed_kmh']:g} | {h} | "
            f"{b['raw_offset']['rmse']:.1f} / {b['filtered_offset']['rmse']:.1f} | "
            f"{a['raw_offset']['rmse']:.1f} / {a['filtered_offset']['rmse']:.1f} | "
            f"{a['raw_offset']['p95']:.1f} / {a['filtered_offset']['p95']:.1f} | "
            f"{a['raw_heading']['rmse']:.2f} / {a['filtered_heading']['rmse']:.2f} | "
            f"{a['curvature_1pm_mean']:+.4f} / {a['curvature_truth_1pm']:+.4f} | {a['point_height_mm_end']:.0f} | "
            f"{a['lost']} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_curved"))
    ap.add_argument("--speeds", type=float, nargs="+", default=list(SPEEDS))
    ap.add_argument("--only", nargs="*", help="keep cases whose name contains any of these")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--reuse", action="store_true", help="keep a drive already rendered with the same spec")
    ap.add_argument("--duration-s", type=float, default=2.0, help="length of each drive")
    args = ap.parse_args()
    todo = [replace(c, duration_s=args.duration_s) for c in cases(tuple(args.speeds))]
    if args.only:
        todo = [c for c in todo if any(s in c.name for s in args.only)]
    args.out.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        results = list(pool.map(run_case, todo, [args.out] * len(todo), [args.reuse] * len(todo)))
    (args.out / "results.json").write_text(json.dumps(results, indent=1))
    print(table(results))


if __name__ == "__main__":
    main()
