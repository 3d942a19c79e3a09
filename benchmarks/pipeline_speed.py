"""Per-frame latency of the whole classical pipeline: a reference revision against the working tree, interleaved.

Two pipelines, one classical detector (issue 15's targets):

* ``calib`` — the ground-plane pipeline (:class:`cropline.offset.pipeline.OffsetPipeline`: detect → plant points
  → ground plane → joint row fit with the curve test and the row-based point height → IMM filter) on rendered
  640×480 drives (the paper's D435): straight rows at 0.63, 1.56, 2.25 and 10 km/h, an R 200 m arc and an
  S-curve;
* ``flat`` — the image-space pipeline (:class:`cropline.offset.image_space.ImageSpacePipeline`: no calibration)
  on 856×480 frames: the real maize video when present (``../shared/data/maize_video``) and two rendered drives
  of the same camera with a wider sensor.

The reference is any git revision (``--ref``): its ``cropline/`` is extracted with ``git archive`` into a
temporary folder and imported from there in a child process; the working tree's runs in another. Children
alternate round by round (ref, new, new, ref, …) so that the ratios are fair on a noisy shared machine; each
child renders nothing (the drives are rendered once into ``--drives``, an mp4 each, so codec artefacts are in)
and runs every frame once after a short warm-up. Timings per frame: wall clock, or with ``--cpu-time`` this
thread's CPU time (on an overloaded machine closer to what an idle core takes), for the whole frame and for the
pipeline's own stage split (``FrameResult.latency_ms``: detect, project, fit, filter) and, in a second pass
over the frames, the detector's (``benchmarks/classical_speed.py``'s split: index, threshold, morphology,
components, split, mask points; ``mask points`` is part of ``project`` in the pipeline). ``--overlay FILE …``: the
new variant is the reference plus only those working-tree files (others' unfinished edits left out).

Same result: every frame's boxes (count and max corner difference, px), raw offset (the per-frame measurement)
and filtered offset (mm) of the two variants are compared and the largest differences printed.

    python benchmarks/pipeline_speed.py --ref HEAD                         # 3 rounds, 1 and 2 OpenCV threads
    python benchmarks/pipeline_speed.py --ref 5e7d060 --rounds 3 --threads 1 --frames 60 --cpu-time
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before NumPy loads: small BLAS calls stall on a busy machine

import argparse  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tarfile  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CAMERA = ROOT / "calibration" / "d435_paper.yaml"
VIDEO = ROOT.parent / "shared" / "data" / "maize_video" / "field_rows_856x480_60fps.mp4"
STAGES = ("detect", "project", "fit", "filter")
DETECT_STAGES = ("index", "threshold", "morphology", "components", "split", "mask points")
#: (name, pipeline, speed km/h, row shape (kind, kwargs), sensor width px)
DRIVES = (("straight 0.63 km/h", "calib", 0.63, ("straight", {}), 640),
          ("straight 1.56 km/h", "calib", 1.56, ("straight", {}), 640),
          ("straight 2.25 km/h", "calib", 2.25, ("straight", {}), 640),
          ("straight 10 km/h", "calib", 10.0, ("straight", {}), 640),
          ("arc R200 5 km/h", "calib", 5.0, ("arc", {"radius_m": 200.0}), 640),
          ("S-curve 300/60 5 km/h", "calib", 5.0, ("s_curve", {"amplitude_mm": 300.0, "wavelength_m": 60.0}), 640),
          ("wide 1.56 km/h", "flat", 1.56, ("straight", {}), 856),
          ("wide 10 km/h", "flat", 10.0, ("straight", {}), 856))
REAL = ("real video", "flat")


def slug(name: str) -> str:
    return "".join(c if c.isalnum() or c == "." else "_" for c in name)


def camera_text(width: int) -> str:
    """The paper's camera, or the same one with a wider sensor (same focal length, centred principal point)."""
    text = CAMERA.read_text()
    if width != 640:
        text = text.replace("image_width: 640", f"image_width: {width}")
        text = text.replace("332.45650000000001", f"{332.4565 + (width - 640) / 2:.8f}")
    return text


def render_drives(folder: Path, duration_s: float, seed: int) -> None:
    """Render every drive of :data:`DRIVES` that ``folder`` lacks (mp4 + camera + ground truth)."""
    from cropline.synth.curves import RowShape
    from cropline.synth.drive import DriveSpec, render_drive
    from cropline.synth.field import FieldSpec
    from cropline.synth.trajectory import TrajectorySpec

    folder.mkdir(parents=True, exist_ok=True)
    for name, _, speed, (kind, shape_kw), width in DRIVES:
        out = folder / slug(name)
        if (out / "drive.mp4").exists():
            continue
        cam = folder / f"camera_{width}.yaml"
        cam.write_text(camera_text(width))
        spec = DriveSpec(speed_kmh=speed, duration_s=duration_s, fps=30.0, seed=seed, exposure_ms=2.0,
                         trajectory=TrajectorySpec(kinds=("constant", "sine", "random_walk"), initial_mm=50.0,
                                                   amplitude_mm=60.0,
                                                   period_m=max(6.0, speed / 3.6 * duration_s / 1.5),
                                                   walk_mm_per_sqrt_m=20.0),
                         field=FieldSpec(missing_rate=0.1, weeds_per_m2=2.0, seed=seed,
                                         row_shape=RowShape(kind, **shape_kw)))
        print(f"rendering {name} …", flush=True)
        render_drive(spec, cam, out, force=True, progress=False, write_boxes=False)


def read_frames(path: Path, limit: int | None) -> list:
    import cv2

    cap = cv2.VideoCapture(str(path))
    frames = []
    while limit is None or len(frames) < limit:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return frames


def cases(drives: Path, with_video: bool) -> list[tuple[str, str, Path, float | None]]:
    """``(name, pipeline, video, speed m/s)`` of every case run."""
    out = [(name, kind, drives / slug(name) / "drive.mp4", speed / 3.6) for name, kind, speed, _, _ in DRIVES]
    if with_video and VIDEO.exists():
        out.insert(len([d for d in DRIVES if d[1] == "calib"]), (REAL[0], REAL[1], VIDEO, None))
    return out


def child(args: argparse.Namespace) -> None:
    """Run every case with the ``cropline`` found in ``args.src``; write per-frame timings and results."""
    sys.path.insert(0, str(args.src))
    import cv2

    import cropline
    from cropline.detect.classical import ClassicalDetector
    from cropline.geometry import load_camera_file
    from cropline.offset.image_space import ImageSpacePipeline
    from cropline.offset.pipeline import OffsetPipeline, PipelineConfig

    assert Path(cropline.__file__).resolve().is_relative_to(Path(args.src).resolve()), cropline.__file__
    sys.path.insert(1, str(ROOT / "benchmarks"))
    import classical_speed as staged  # its stage split, on this cropline's detector and mask points

    assert Path(staged.new.__file__).resolve().is_relative_to(Path(args.src).resolve()), staged.new.__file__
    cv2.setNumThreads(args.threads[0])
    wall = time.perf_counter
    if args.cpu_time:  # the pipeline's own stage timings (perf_counter) become this thread's CPU time
        time.perf_counter = time.thread_time
    result = {}
    for name, kind, video, speed in cases(args.drives, not args.no_video):
        frames = read_frames(video, args.frames)

        def make(kind: str = kind, video: Path = video, speed: float | None = speed):
            if kind == "calib":
                model = load_camera_file(video.parent / "camera.yaml").model()
                return OffsetPipeline(ClassicalDetector(work_scale=args.work_scale), model,
                                      PipelineConfig(speed_mps=speed))
            return ImageSpacePipeline(ClassicalDetector(work_scale=args.work_scale))

        warm = make()
        for i, img in enumerate(frames[:args.warmup]):
            warm.process(img, i / 30.0, i)
        pipe = make()
        n = len(frames)
        rec = {k: np.full(n, np.nan) for k in ("wall_ms", "cpu_ms", "raw_mm", "filtered_mm", "raw_deg",
                                               "filtered_deg")}
        stage = np.zeros((n, len(STAGES)))
        boxes, counts = [], np.zeros(n, np.int64)
        for i, img in enumerate(frames):
            c0, t0 = time.thread_time(), wall()
            res = pipe.process(img, i / 30.0, i)
            t1, c1 = wall(), time.thread_time()
            rec["wall_ms"][i], rec["cpu_ms"][i] = (t1 - t0) * 1000, (c1 - c0) * 1000
            stage[i] = [res.latency_ms[s] for s in STAGES]
            if res.measurement is not None:
                rec["raw_mm"][i], rec["raw_deg"][i] = res.measurement.offset_mm, res.measurement.heading_deg
            rec["filtered_mm"][i], rec["filtered_deg"][i] = res.output.offset_mm, res.output.heading_deg
            boxes.append(res.detections.xyxy_px.reshape(-1, 4))
            counts[i] = len(res.detections)
        for k, v in rec.items():
            result[f"{name}|{k}"] = v
        result[f"{name}|stages"] = stage
        result[f"{name}|boxes"] = np.concatenate(boxes) if boxes else np.zeros((0, 4))
        result[f"{name}|counts"] = counts
        # the detector's own stages (benchmarks/classical_speed.py's split of ClassicalDetector.analyse)
        det = ClassicalDetector()
        det_stage = np.zeros((n, len(DETECT_STAGES)))
        for i, img in enumerate(frames):
            clock = staged.Clock()
            staged.new_stages(img, det, clock)
            det_stage[i] = [clock.ms.get(s, 0.0) for s in DETECT_STAGES]
        result[f"{name}|det_stages"] = det_stage
    np.savez(args.out, **result)


def extract(ref: str, dest: Path) -> Path:
    """``cropline/`` of git revision ``ref`` under ``dest``."""
    data = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "cropline"], check=True,
                          capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(dest, filter="data")
    return dest


def pct(x: np.ndarray, q: float) -> float:
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if len(x) else float("nan")


def max_diff(a: np.ndarray, b: np.ndarray) -> tuple[float, int]:
    """Largest ``|a − b|`` over frames where both are finite, and the frames where only one is."""
    fa, fb = np.isfinite(a), np.isfinite(b)
    both = fa & fb
    worst = float(np.abs(a[both] - b[both]).max()) if both.any() else 0.0
    return worst, int(np.count_nonzero(fa != fb))


def report(runs: dict[str, list[dict]], case_list: list, threads: int, cpu: bool) -> dict:
    """Print the tables for one thread count; return the numbers."""
    out: dict = {}
    clock = "cpu_ms" if cpu else "wall_ms"
    for kind, title in (("calib", "ground plane (calibrated)"), ("flat", "image space (no calibration)")):
        names = [c[0] for c in case_list if c[1] == kind]
        if not names:
            continue
        print(f"\n{title}, OpenCV threads {threads}, {'thread CPU' if cpu else 'wall'} ms per frame, "
              f"cases: {', '.join(names)}")
        print("| stage | ref p50 | ref p99 | new p50 | new p99 | ref/new p50 | new FPS (p50) |")
        print("|---|---|---|---|---|---|---|")
        rows = {}
        stage_rows = [("pipeline", "", None), *((s, "stages", i) for i, s in enumerate(STAGES)),
                      *((f"detect: {s}", "det_stages", i) for i, s in enumerate(DETECT_STAGES))]
        for label, key, idx in stage_rows:
            vals = {}
            for v in ("ref", "new"):
                parts = []
                for r in runs[v]:
                    for nm in names:
                        parts.append(r[f"{nm}|{clock}"] if idx is None else r[f"{nm}|{key}"][:, idx])
                vals[v] = np.concatenate(parts)
            if kind == "flat" and label in ("project", "detect: mask points"):
                continue
            o50, o99, n50, n99 = pct(vals["ref"], 50), pct(vals["ref"], 99), pct(vals["new"], 50), pct(vals["new"], 99)
            fps = f"{1000 / n50:.0f}" if label == "pipeline" else ""
            print(f"| {label} | {o50:.2f} | {o99:.2f} | {n50:.2f} | {n99:.2f} | {o50 / n50:.2f}x | {fps} |")
            rows[label] = {"ref_p50": o50, "ref_p99": o99, "new_p50": n50, "new_p99": n99}
        out[kind] = rows
    print("\nsame result (first round of each):")
    a, b = runs["ref"][0], runs["new"][0]
    checks = {}
    for name, *_ in case_list:
        ca, cb = a[f"{name}|counts"], b[f"{name}|counts"]
        same = ca == cb
        worst_box = 0.0
        if same.all():
            ba, bb = a[f"{name}|boxes"], b[f"{name}|boxes"]
            worst_box = float(np.abs(ba - bb).max()) if len(ba) else 0.0
        raw, raw_nan = max_diff(a[f"{name}|raw_mm"], b[f"{name}|raw_mm"])
        filt, filt_nan = max_diff(a[f"{name}|filtered_mm"], b[f"{name}|filtered_mm"])
        head, _ = max_diff(a[f"{name}|filtered_deg"], b[f"{name}|filtered_deg"])
        print(f"  {name}: {len(ca)} frames, {int(cb.sum())} boxes; frames with another box count "
              f"{int((~same).sum())}, max box corner diff {worst_box:.3g} px; max |raw offset diff| {raw:.3g} mm "
              f"(measured in one only: {raw_nan}), max |filtered offset diff| {filt:.3g} mm (in one only: "
              f"{filt_nan}), max |filtered heading diff| {head:.3g} deg")
        checks[name] = {"frames": len(ca), "count_diff": int((~same).sum()), "box_px": worst_box, "raw_mm": raw,
                        "raw_one_only": raw_nan, "filtered_mm": filt, "filtered_one_only": filt_nan,
                        "heading_deg": head}
    out["same"] = checks
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="HEAD", help="git revision to compare against (its cropline/)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--frames", type=int, default=None, help="at most this many frames per case")
    ap.add_argument("--warmup", type=int, default=3, help="frames run on a throw-away pipeline first")
    ap.add_argument("--duration-s", type=float, default=4.0, help="length of each rendered drive")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--drives", type=Path, default=ROOT / "runs" / "pipeline_speed_drives")
    ap.add_argument("--no-video", action="store_true", help="skip the real video even if present")
    ap.add_argument("--cpu-time", action="store_true", help="table thread CPU time instead of wall time")
    ap.add_argument("--work-scale", type=float, default=1.0,
                    help="the classical detector's working resolution (cropline offset --work-scale)")
    ap.add_argument("--overlay", nargs="+", default=None, metavar="FILE",
                    help="new = the reference with only these working-tree files (paths from the repository root, "
                         "under cropline/) instead of the whole working tree: leaves out others' unfinished edits")
    ap.add_argument("--json", type=Path, default=None, help="write the numbers here")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--src", type=Path, default=ROOT, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args)
        return
    render_drives(args.drives, args.duration_s, args.seed)
    case_list = cases(args.drives, not args.no_video)
    import cv2

    loads = [os.getloadavg()[0]]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
          f"{loads[0]:.1f}; OpenCV {cv2.__version__}, NumPy {np.__version__}; ref {args.ref} vs working tree; "
          f"{args.rounds} rounds, interleaved; work scale {args.work_scale:g} (the detector's sub-stages: full size)")
    summary: dict = {"ref": args.ref, "rounds": args.rounds, "threads": {}}
    with tempfile.TemporaryDirectory() as tmp:
        src = {"ref": extract(args.ref, Path(tmp) / "ref"), "new": ROOT}
        if args.overlay:  # the reference plus only these files of the working tree
            src["new"] = extract(args.ref, Path(tmp) / "new")
            for name in args.overlay:
                (src["new"] / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(ROOT / name, src["new"] / name)
        for threads in args.threads:
            runs: dict[str, list[dict]] = {"ref": [], "new": []}
            for r in range(args.rounds):
                for variant in ("ref", "new") if r % 2 == 0 else ("new", "ref"):
                    out = Path(tmp) / f"{variant}_{threads}_{r}.npz"
                    cmd = [sys.executable, __file__, "--child", "--src", str(src[variant]), "--out", str(out),
                           "--threads", str(threads), "--warmup", str(args.warmup), "--drives", str(args.drives),
                           "--work-scale", str(args.work_scale)]
                    cmd += (["--frames", str(args.frames)] if args.frames else []) + (
                        ["--no-video"] if args.no_video else []) + (["--cpu-time"] if args.cpu_time else [])
                    subprocess.run(cmd, check=True, cwd=tmp)
                    with np.load(out) as z:
                        runs[variant].append(dict(z))
                    loads.append(os.getloadavg()[0])
            summary["threads"][threads] = report(runs, case_list, threads, args.cpu_time)
    summary["load_average"] = {"min": min(loads), "max": max(loads), "mean": float(np.mean(loads))}
    print(f"\nload average (1 min) during the runs: {min(loads):.1f} … {max(loads):.1f}, mean {np.mean(loads):.1f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
