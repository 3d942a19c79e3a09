"""Curved rows, plant heights, other cameras: offset and heading accuracy, raw and filtered, side by side.

Each case renders a short synthetic drive (``cropline.synth``: exact truth along the curve at the implement), runs
the classical detector and the ground-plane pipeline over the mp4 twice and scores both against the truth:

* ``before`` — the previous pipeline: straight rows only, the fixed Kalman filter (``FilterConfig(adaptive=False)``)
  and the plant point's height from the box shapes (``height_estimator="boxes"``);
* ``after`` — curved rows chosen by model selection, the adaptive filter, the row-based height;
* ``oracle`` — ``after``'s stages after detection (:meth:`~cropline.offset.pipeline.OffsetPipeline.process_points`)
  fed each frame's *true* plant positions (every maize plant of ``plants.csv`` in the image and within the
  renderer's range, exact, weight 1): a perfect detector's floor. What is left there is the plants' own scatter
  about the row line (12 mm), the row model (a quadratic over the view) and the filter; the gap between ``after``
  and ``oracle`` is the detector's share.

``--ground-map-m M``: ``after`` and ``oracle`` keep a ground map (:mod:`cropline.rows.ground_map`) fed by the
drive's gyro (``yaw.csv``); it needs the tractor to have driven past the gap between the view and the implement,
so use it with ``--duration-s`` long enough for that (``--no-before`` skips the previous pipeline's run).

For each: offset RMSE and p95 of ``|error|`` (mm) and heading RMSE (deg), raw (per frame) and filtered, over the
frames where both exist; the filter's lost frames are counted; the filter's median time per frame (ms). Then a summary
of the aims (issue 17) for the ``after`` pipeline, per camera group: drives where the filtered offset is worse
than the raw one, the largest filtered RMSE, drives within 5 mm, and the worst ratio of a curved drive's filtered
RMSE to the straight drive's at the same camera, speed and height.

Cameras (``benchmarks/cameras/``): used for tuning — the paper's D435 (``calibration/d435_paper.yaml``, the
implement at the tractor origin, 1.5 m behind the first plants it sees) and ``tune_c_1024x576.yaml`` (2.0 m / 25°,
roll −0.5°, yaw 1°, the implement 2 m behind: a far extrapolation); **not used for tuning** — ``bench_a``
(1280×720 fx 900 at 1.8 m / 22° with roll 1°, yaw −1.5°, the implement 1.5 m behind) and ``bench_b`` (800×600
fx 600 at 1.2 m / 45°, the implement 0.8 m behind).

Grids (``--grid``): ``reduced`` (default) — straight, R200, R500 and S300/60 at 1.56, 5 and 15 km/h; the untuned
cameras at plant heights 0, 150 and 300 mm each, the tuning cameras at 150 mm (and 0 / 300 mm at 5 km/h): 112 drives.
``full`` — every camera, straight, R200, R500, R1000 and S300/60 at 0.63 … 15 km/h with 150 mm plants, and at
5 km/h with 0, 60, 150 and 300 mm plants: 180 drives.

    python benchmarks/rows_curved.py --out runs/bench_curved                  # the reduced grid (~40 min, 1 core)
    python benchmarks/rows_curved.py --out runs/bench_curved --grid full      # ~80 min on 1 core
    python benchmarks/rows_curved.py --only a1280_straight --workers 1        # a quick look
    python benchmarks/rows_curved.py --out runs/bench_curved --reuse          # re-score the rendered drives
    python benchmarks/rows_curved.py --out runs/long --speeds 5 15 --only _h150 --duration-s 8 --no-before \
        --ground-map-m 6                                                      # steady state, with the map
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from cropline.detect.classical import ClassicalDetector
from cropline.geometry import load_camera_file
from cropline.geometry.frames import tractor_from_field_xy
from cropline.offset.filter import FilterConfig
from cropline.offset.motion import YawRates, read_yaw_log
from cropline.offset.pipeline import OffsetPipeline, PipelineConfig
from cropline.rows.fit import RowFitConfig
from cropline.rows.points import PlantPoints
from cropline.sources import open_source
from cropline.synth.curves import RowShape
from cropline.synth.drive import DriveSpec, curved_ground_truth, drive_poses, read_ground_truth, render_drive
from cropline.synth.field import FieldSpec
from cropline.synth.trajectory import TrajectorySpec

ROOT = Path(__file__).resolve().parents[1]
CAMERAS = {"d435": ROOT / "calibration" / "d435_paper.yaml",
           "c1024": ROOT / "benchmarks" / "cameras" / "tune_c_1024x576.yaml",
           "a1280": ROOT / "benchmarks" / "cameras" / "bench_a_1280x720.yaml",
           "b800": ROOT / "benchmarks" / "cameras" / "bench_b_800x600.yaml"}
TUNING = ("d435", "c1024")  # the filter's and the curve choice's parameters were chosen on these
UNTUNED = ("a1280", "b800")
SHAPES = {"straight": RowShape(), "R200": RowShape("arc", radius_m=200.0), "R500": RowShape("arc", radius_m=500.0),
          "R1000": RowShape("arc", radius_m=-1000.0), "S300/60": RowShape("s_curve", amplitude_mm=300.0,
                                                                          wavelength_m=60.0)}
SPEEDS = (0.63, 1.56, 2.25, 5.0, 10.0, 15.0)
HEIGHTS = (0.0, 60.0, 150.0, 300.0)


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


def cases(grid: str = "reduced", speeds: tuple[float, ...] | None = None) -> list[Case]:
    """The drives of a grid (see the module docstring); ``speeds`` keeps only those."""
    out: list[Case] = []
    if grid == "reduced":
        for cam in (*TUNING, *UNTUNED):
            for shape in ("straight", "R200", "R500", "S300/60"):
                for v in (1.56, 5.0, 15.0):
                    for h in (0.0, 150.0, 300.0):
                        if cam in TUNING and h != 150.0 and v != 5.0:
                            continue
                        out.append(Case(cam, shape, v, h))
    elif grid == "full":
        for cam in (*TUNING, *UNTUNED):
            for shape in SHAPES:
                out += [Case(cam, shape, v, 150.0) for v in SPEEDS]
                out += [Case(cam, shape, 5.0, h) for h in HEIGHTS if h != 150.0]
    else:
        raise ValueError(f"grid must be 'reduced' or 'full', got {grid!r}")
    if speeds is not None:
        out = [c for c in out if c.speed_kmh in speeds]
    return out


def _stats(err: np.ndarray) -> dict:
    err = err[np.isfinite(err)]
    if not len(err):
        return {"rmse": math.nan, "p95": math.nan, "n": 0}
    return {"rmse": float(np.sqrt(np.mean(err**2))), "p95": float(np.percentile(np.abs(err), 95)), "n": len(err)}


def _video_frames(drive: Path, config: PipelineConfig, gt: dict):
    """The pipeline over the drive's mp4, one :class:`FrameResult` per frame."""
    cam = load_camera_file(drive / "camera.yaml")
    pipe = OffsetPipeline(ClassicalDetector(), cam.model(), config)
    yaw = _gyro(drive, config)
    source = open_source(str(drive / "drive.mp4"))
    try:
        for frame in source:
            t = float(gt["time_s"][frame.index])
            yield pipe.process(frame.image_bgr, t, frame.index, yaw_rate_dps=yaw(t) if yaw else None)
    finally:
        source.close()


def _gyro(drive: Path, config: PipelineConfig) -> YawRates | None:
    """The drive's yaw rates (``yaw.csv``, the simulated gyro) when the ground map is on: the map needs them."""
    return YawRates(read_yaw_log(drive / "yaw.csv")) if config.ground_map_mm > 0 and \
        config.ground_map_yaw == "gyro" else None


def _oracle_frames(drive: Path, config: PipelineConfig, gt: dict, spec: DriveSpec):
    """The same stages after detection, fed each frame's true plant positions instead of detections: every maize
    plant of ``plants.csv`` (not missing) whose ground point is inside the image and within the renderer's plant
    range, at its exact tractor-frame position, weight 1. A perfect detector's floor: what is left is the plants'
    own scatter about the row (``FieldSpec.jitter_across_mm``), the row model and the filter."""
    cam_file = load_camera_file(drive / "camera.yaml")
    model = cam_file.model()
    intr = model.intrinsics
    plants = np.genfromtxt(drive / "plants.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    keep = (plants["kind"] == "maize") & (plants["missing"] == 0)
    xy_field = np.column_stack((plants["x_field_mm"][keep], plants["y_field_mm"][keep])).astype(np.float64)
    lat_w, head_w, *_ = curved_ground_truth(drive_poses(spec), cam_file, spec.field.row_shape)
    foot = np.asarray(model.mount.position_tractor_mm[:2], dtype=np.float64)
    pipe = OffsetPipeline(ClassicalDetector(), model, replace(config, point_height_mm=0.0))
    yaw = _gyro(drive, config)
    for i in range(len(gt["time_s"])):
        xy = tractor_from_field_xy(xy_field, float(lat_w[i]), float(gt["distance_mm"][i]), float(head_w[i]))
        near = np.hypot(xy[:, 0] - foot[0], xy[:, 1] - foot[1]) <= spec.field.plant_range_mm
        xy = xy[near & (xy[:, 1] > foot[1])]
        uv = model.ground_to_pixel(xy)
        inside = (np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] < intr.width_px)
                  & (uv[:, 1] >= 0) & (uv[:, 1] < intr.height_px))
        n = int(inside.sum())
        pts = PlantPoints(uv[inside], xy[inside], np.ones(n), np.arange(n))
        t = float(gt["time_s"][i])
        yield pipe.process_points(pts, t, i, point_height_mm=0.0, yaw_rate_dps=yaw(t) if yaw else None)


def _score(frames, gt: dict) -> dict:
    raw_o, raw_h, fil_o, fil_h, kap, ext, hgt, fms, fil_s = ([] for _ in range(9))
    i = 0
    for r in frames:
        m, o = r.measurement, r.output
        raw_o.append(m.offset_mm - gt["offset_mm"][i] if m else math.nan)
        raw_h.append(m.heading_deg - gt["heading_deg"][i] if m else math.nan)
        fil_o.append(o.offset_mm - gt["offset_mm"][i])
        fil_h.append(o.heading_deg - gt["heading_deg"][i])
        fil_s.append(o.offset_std_mm)
        kap.append(m.curvature_1pm if m else math.nan)
        ext.append(m.extrapolation_mm if m else math.nan)
        hgt.append(r.point_height_mm)
        fms.append(r.latency_ms["filter"])
        i += 1
    raw_o, raw_h, fil_o, fil_h, fil_s = (np.array(a) for a in (raw_o, raw_h, fil_o, fil_h, fil_s))
    both = np.isfinite(raw_o) & np.isfinite(fil_o)
    stated = both & np.isfinite(fil_s)
    return {"frames": i, "lost": int(np.count_nonzero(~np.isfinite(fil_o))),
            "raw_offset": _stats(raw_o[both]), "filtered_offset": _stats(fil_o[both]),
            "raw_heading": _stats(raw_h[both]), "filtered_heading": _stats(fil_h[both]),
            "raw_offset_errors_mm": [float(v) for v in raw_o], "filtered_offset_errors_mm": [float(v) for v in fil_o],
            # is the stated error honest: the share of frames within 2σ of the truth (a Gaussian's: 95 %)
            "filtered_within_2sigma": (float(np.mean(np.abs(fil_o[stated]) <= 2.0 * fil_s[stated]))
                                       if stated.any() else math.nan),
            "curvature_1pm_mean": float(np.nanmean(kap)) if np.any(np.isfinite(kap)) else math.nan,
            "curvature_truth_1pm": float(np.mean(gt["curvature_1pm"])),
            "extrapolation_mm_max": float(np.nanmax(ext)) if np.any(np.isfinite(ext)) else math.nan,
            "point_height_mm_end": float(hgt[-1]) if hgt else math.nan,
            "filter_ms_median": float(np.median(fms)) if fms else math.nan}


def _run_pipeline(drive: Path, config: PipelineConfig) -> dict:
    gt = read_ground_truth(drive / "ground_truth.csv")
    return _score(_video_frames(drive, config, gt), gt)


def _run_oracle(drive: Path, config: PipelineConfig, spec: DriveSpec) -> dict:
    gt = read_ground_truth(drive / "ground_truth.csv")
    return _score(_oracle_frames(drive, config, gt, spec), gt)


def run_case(case: Case, out: Path, reuse: bool = False, ground_map_mm: float = 0.0, before: bool = True,
             map_yaw: str = "gyro") -> dict:
    """Render (or reuse) one drive and score it: ``before`` (unless ``before=False``), ``after`` and ``oracle``;
    ``ground_map_mm`` > 0: ``after`` and ``oracle`` keep a ground map that long, turned by the drive's gyro
    (``map_yaw="gyro"``) or by the plants two frames both saw (``"points"``, no gyro)."""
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
    after = PipelineConfig(speed_mps=v / 3.6, implement_xy_tractor_mm=imp, ground_map_mm=ground_map_mm,
                           ground_map_yaw=map_yaw)
    previous = replace(after, filter=FilterConfig(adaptive=False), height_estimator="boxes",
                       row=RowFitConfig(fit_curvature=False), ground_map_mm=0.0)
    result = {"case": asdict(case), "name": case.name, "render_s": t1 - t0, "ground_map_mm": ground_map_mm,
              "map_yaw": map_yaw}
    if before:
        result["before"] = _run_pipeline(drive, previous)
    result["after"] = _run_pipeline(drive, after)
    result["oracle"] = _run_oracle(drive, after, spec)
    result["process_s"] = time.perf_counter() - t1
    (out / f"{case.name}.json").write_text(json.dumps(result, indent=1))
    return result


def table(results: list[dict]) -> str:
    lines = ["| camera | rows | km/h | plants | before: raw / filtered RMSE mm | after: raw / filtered RMSE mm | "
             "after p95 raw / filtered mm | after heading RMSE raw / filtered deg | κ fit / truth 1/m | "
             "height mm | lost | oracle: raw / filtered RMSE mm |", "|" + "---|" * 12]

    def pair(run: dict | None) -> str:
        return "–" if run is None else f"{run['raw_offset']['rmse']:.1f} / {run['filtered_offset']['rmse']:.1f}"

    for r in results:
        c, a = r["case"], r["after"]
        h = "V4" if c["height_mm"] is None else f"{c['height_mm']:g} mm"
        worse = " **(worse)**" if a["filtered_offset"]["rmse"] > a["raw_offset"]["rmse"] else ""
        lines.append(
            f"| {c['camera']} | {c['shape']} | {c['speed_kmh']:g} | {h} | {pair(r.get('before'))} | "
            f"{pair(a)}{worse} | "
            f"{a['raw_offset']['p95']:.1f} / {a['filtered_offset']['p95']:.1f} | "
            f"{a['raw_heading']['rmse']:.2f} / {a['filtered_heading']['rmse']:.2f} | "
            f"{a['curvature_1pm_mean']:+.4f} / {a['curvature_truth_1pm']:+.4f} | {a['point_height_mm_end']:.0f} | "
            f"{a['lost']} | {pair(r.get('oracle'))} |")
    return "\n".join(lines)


def aims(results: list[dict], key: str = "after") -> dict:
    """Issue 17's aims for ``results[*][key]``: per camera group, drives where filtered > raw (offset RMSE; and
    heading), the largest filtered RMSE, drives ≤ 5 mm, and the worst curved/straight ratio of filtered RMSEs at
    the same camera, speed and plant height."""
    groups = {"tuning cameras": [r for r in results if r["case"]["camera"] in TUNING],
              "untuned cameras": [r for r in results if r["case"]["camera"] not in TUNING]}
    out = {}
    for name, rs in groups.items():
        if not rs:
            continue
        f = [r[key]["filtered_offset"]["rmse"] for r in rs]
        raw = [r[key]["raw_offset"]["rmse"] for r in rs]
        straight = {(r["case"]["camera"], r["case"]["speed_kmh"], r["case"]["height_mm"]):
                    r[key]["filtered_offset"]["rmse"] for r in rs if r["case"]["shape"] == "straight"}
        ratios = [(r[key]["filtered_offset"]["rmse"] / straight[k], r["name"]) for r in rs
                  if r["case"]["shape"] != "straight"
                  and (k := (r["case"]["camera"], r["case"]["speed_kmh"], r["case"]["height_mm"])) in straight]
        worse = [r["name"] for r, a, b in zip(rs, f, raw, strict=True) if a > b]
        out[name] = {
            "drives": len(rs),
            "filtered_worse_than_raw": len(worse), "worse_drives": worse,
            "heading_filtered_worse_than_raw": sum(r[key]["filtered_heading"]["rmse"] > r[key]["raw_heading"]["rmse"]
                                                   for r in rs),
            "max_filtered_rmse_mm": float(np.nanmax(f)), "max_filtered_rmse_drive": rs[int(np.nanargmax(f))]["name"],
            "drives_within_5mm": int(np.sum(np.asarray(f) <= 5.0)),
            "mean_filtered_over_raw": float(np.nanmean(np.asarray(f) / np.asarray(raw))),
            "max_curved_over_straight": max(ratios)[0] if ratios else math.nan,
            "max_curved_over_straight_drive": max(ratios)[1] if ratios else "",
            "curved_within_1.5x_of_straight": sum(q <= 1.5 for q, _ in ratios), "curved_drives": len(ratios),
            "filter_ms_median": float(np.nanmedian([r[key]["filter_ms_median"] for r in rs])),
            "median_within_2sigma": float(np.nanmedian([r[key].get("filtered_within_2sigma", math.nan)
                                                        for r in rs])),
        }
    return out


def aims_text(summary: dict) -> str:
    lines = []
    for name, s in summary.items():
        lines.append(
            f"{name}: {s['drives']} drives; filtered worse than raw on {s['filtered_worse_than_raw']} "
            f"{s['worse_drives'] if s['worse_drives'] else ''}(heading: {s['heading_filtered_worse_than_raw']}); "
            f"max filtered RMSE {s['max_filtered_rmse_mm']:.1f} mm ({s['max_filtered_rmse_drive']}); "
            f"≤ 5 mm on {s['drives_within_5mm']}; mean filtered/raw {s['mean_filtered_over_raw']:.2f}; "
            f"curved/straight ≤ 1.5 on {s['curved_within_1.5x_of_straight']} of {s['curved_drives']} "
            f"(worst {s['max_curved_over_straight']:.2f}, {s['max_curved_over_straight_drive']}); "
            f"filter {s['filter_ms_median']:.3f} ms/frame (median); "
            f"frames within 2σ of the truth {100 * s.get('median_within_2sigma', math.nan):.0f} % (median drive)")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_curved"))
    ap.add_argument("--grid", choices=("reduced", "full"), default="reduced")
    ap.add_argument("--speeds", type=float, nargs="+", default=None, help="keep only these speeds (km/h)")
    ap.add_argument("--only", nargs="*", help="keep cases whose name contains any of these")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--reuse", action="store_true", help="keep a drive already rendered with the same spec")
    ap.add_argument("--duration-s", type=float, default=2.0, help="length of each drive")
    ap.add_argument("--ground-map-m", type=float, default=0.0,
                    help="after and oracle keep a ground map this long (m), turned as --map-yaw says")
    ap.add_argument("--map-yaw", choices=("gyro", "points"), default="gyro",
                    help="what turns the ground map: the drive's gyro, or the plants two frames both saw")
    ap.add_argument("--no-before", action="store_true", help="skip the previous pipeline's run")
    args = ap.parse_args()
    todo = [replace(c, duration_s=args.duration_s)
            for c in cases(args.grid, tuple(args.speeds) if args.speeds else None)]
    if args.only:
        todo = [c for c in todo if any(s in c.name for s in args.only)]
    args.out.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        n = len(todo)
        results = list(pool.map(run_case, todo, [args.out] * n, [args.reuse] * n, [args.ground_map_m * 1000.0] * n,
                                [not args.no_before] * n, [args.map_yaw] * n))
    summary = {"after": aims(results), "oracle": aims(results, "oracle")}
    if not args.no_before:
        summary["before"] = aims(results, "before")
    (args.out / "results.json").write_text(json.dumps({"results": results, "aims": summary}, indent=1))
    print(table(results))
    print("\nAims (after):\n" + aims_text(summary["after"]))
    print("\nAims (oracle: the true plant positions instead of detections, a perfect detector's floor):\n"
          + aims_text(summary["oracle"]))
    if "before" in summary:
        print("\nAims (before: straight rows, fixed filter, box height):\n" + aims_text(summary["before"]))


if __name__ == "__main__":
    main()
