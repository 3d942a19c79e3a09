"""Per-frame cost of the image-space row detector, tracked (new) against the pre-tracking one (old), interleaved.

The old implementation is a frozen copy, :mod:`benchmarks._image_rows_reference` (the search of every frame from
scratch, BFGS polish). Both run in the same process on the same frames, frame by frame in alternating order, so
the ratios are fair on a noisy shared machine; absolute milliseconds depend on its load. Each timing is taken
twice: wall clock (``perf_counter``) and this thread's CPU time (``thread_time``), which a machine busy with
other processes inflates far less — on a loaded machine read the CPU columns for what a frame costs.

1. **Row fit** (``ImageRowDetector.__call__`` on the vegetation mask, the pipeline's ``fit`` stage) on the real
   856×480 maize video and on a synthetic drive (640×480): old, new (tracking), and new with
   ``warm_start=False`` (the cold path single images such as CRBD take).
2. **Whole image-space pipeline** (:class:`cropline.offset.image_space.ImageSpacePipeline`: classical detector,
   rows, filter) on the same videos, old rows vs new rows, with what the offset CLI reports about steadiness:
   frames with rows found, filter states, frame-to-frame jitter of the filtered offset.

    OMP_NUM_THREADS=1 python benchmarks/image_rows_speed.py
    OMP_NUM_THREADS=1 python benchmarks/image_rows_speed.py --synthetic-frames 60 --json runs/image_rows_speed.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections import Counter
from functools import partial
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

import _image_rows_reference as reference  # noqa: E402

from cropline.detect.classical import ClassicalDetector  # noqa: E402
from cropline.offset.image_space import ImageSpaceConfig, ImageSpacePipeline  # noqa: E402
from cropline.rows.image_rows import ImageRowDetector  # noqa: E402

VIDEO = REPO / ".." / "shared" / "data" / "maize_video" / "field_rows_856x480_60fps.mp4"
CAMERA = REPO / "calibration" / "d435_paper.yaml"


def read_video(path: Path, limit: int | None) -> tuple[list[np.ndarray], float]:
    cap = cv2.VideoCapture(str(path))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    frames = []
    while limit is None or len(frames) < limit:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    return frames, float(fps)


def synthetic_frames(n: int, seed: int) -> tuple[list[np.ndarray], float]:
    """A rendered drive (the paper's mount, 640×480, missing plants and weeds), as in offset_latency.py."""
    from cropline.geometry import load_camera_file
    from cropline.synth.drive import DriveSpec, drive_poses
    from cropline.synth.field import FieldSpec, scene_for_drive

    cam = load_camera_file(CAMERA)
    fps = 30.0
    spec = DriveSpec(speed_kmh=1.56, duration_s=n / fps, fps=fps, seed=seed,
                     field=FieldSpec(missing_rate=0.1, weeds_per_m2=2.0, seed=seed))
    poses = drive_poses(spec)
    scene = scene_for_drive(spec.field, cam.model(), float(poses.track.distance_mm.max()))
    tr = poses.track
    frames = [scene.render(float(tr.lateral_mm[i]), float(tr.distance_mm[i]), float(tr.heading_deg[i])).image_bgr
              for i in range(len(poses))]
    return frames, fps


def stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {"p50": float(np.percentile(a, 50)), "p90": float(np.percentile(a, 90)),
            "p99": float(np.percentile(a, 99)), "max": float(a.max()), "mean": float(a.mean())}


def time_fit(masks: list[np.ndarray], rounds: int) -> dict:
    """The row fit alone on precomputed masks: old, new (tracking) and new cold, interleaved per frame."""
    times: dict[str, list[float]] = {"old": [], "new": [], "new_cold": []}
    cpu: dict[str, list[float]] = {k: [] for k in times}
    paths: Counter[str] = Counter()
    warm_ms: list[float] = []  # the new detector's frames answered by tracking, without the re-acquisitions
    warm_cpu: list[float] = []
    for r in range(rounds):
        new = ImageRowDetector()
        runs = (("old", reference.ImageRowDetector()), ("new", new),
                ("new_cold", partial(ImageRowDetector(), warm_start=False)))
        for i, mask in enumerate(masks):
            order = runs if (i + r) % 2 == 0 else runs[::-1]
            for name, fn in order:
                t, c = time.perf_counter(), time.thread_time()
                fn(mask)
                times[name].append((time.perf_counter() - t) * 1000)
                cpu[name].append((time.thread_time() - c) * 1000)
            paths[str(new.last_path)] += 1
            if new.last_path == "warm":
                warm_ms.append(times["new"][-1])
                warm_cpu.append(cpu["new"][-1])
    return {"ms": {k: stats(v) for k, v in times.items()}, "cpu_ms": {k: stats(v) for k, v in cpu.items()},
            "new_paths": dict(paths), "new_warm_only_ms": stats(warm_ms), "new_warm_only_cpu_ms": stats(warm_cpu)}


def run_pipelines(frames: list[np.ndarray], fps: float) -> dict:
    """The whole image-space pipeline with the old and the new rows, interleaved per frame."""
    pipes = {"old": ImageSpacePipeline(ClassicalDetector(), ImageSpaceConfig(rows=reference.ImageRowDetector())),
             "new": ImageSpacePipeline(ClassicalDetector(), ImageSpaceConfig(rows=ImageRowDetector()))}
    total: dict[str, list[float]] = {k: [] for k in pipes}
    total_cpu: dict[str, list[float]] = {k: [] for k in pipes}
    fit: dict[str, list[float]] = {k: [] for k in pipes}
    states: dict[str, Counter[str]] = {k: Counter() for k in pipes}
    statuses: dict[str, Counter[str]] = {k: Counter() for k in pipes}
    offsets: dict[str, list[float]] = {k: [] for k in pipes}
    names = list(pipes)
    for i, frame in enumerate(frames):
        for name in (names if i % 2 == 0 else names[::-1]):
            t, c = time.perf_counter(), time.thread_time()
            result = pipes[name].process(frame, i / fps, i)
            total[name].append((time.perf_counter() - t) * 1000)
            total_cpu[name].append((time.thread_time() - c) * 1000)
            fit[name].append(result.latency_ms["fit"])
            states[name][result.output.state] += 1
            statuses[name][result.status] += 1
            if result.output.state == "tracking":
                offsets[name].append(result.output.offset_mm)
    out = {}
    for name in pipes:
        a = np.asarray(offsets[name])
        out[name] = {"total_ms": stats(total[name]), "total_cpu_ms": stats(total_cpu[name]),
                     "fit_ms": stats(fit[name]), "states": dict(states[name]),
                     "statuses": dict(statuses[name]),
                     "jitter_mm": float(np.std(np.diff(a))) if len(a) > 2 else float("nan"),
                     "offset_mean_mm": float(a.mean()) if len(a) else float("nan")}
    return out


def print_table(title: str, rows: list[tuple[str, dict, dict]]) -> None:
    print(f"\n{title}")
    print(f"  {'stage':<34}{'old p50':>9}{'new p50':>9}{'ratio':>7}{'old p99':>10}{'new p99':>9}{'ratio':>7}")
    for label, old, new in rows:
        print(f"  {label:<34}{old['p50']:>9.2f}{new['p50']:>9.2f}{old['p50'] / new['p50']:>7.1f}"
              f"{old['p99']:>10.2f}{new['p99']:>9.2f}{old['p99'] / new['p99']:>7.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=None, help="Real-video frames (default: all 274).")
    ap.add_argument("--synthetic-frames", type=int, default=120)
    ap.add_argument("--rounds", type=int, default=1, help="Rounds of the row-fit timing over the masks.")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    videos: dict[str, tuple[list[np.ndarray], float]] = {}
    if VIDEO.is_file():
        videos["real 856x480"] = read_video(VIDEO, args.frames)
    else:
        print(f"real video not found at {VIDEO}; synthetic only")
    if args.synthetic_frames > 0:
        videos["synthetic 640x480"] = synthetic_frames(args.synthetic_frames, args.seed)
    detector = ClassicalDetector()
    result: dict = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                                "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}}
    for name, (frames, fps) in videos.items():
        masks = [detector.mask(f) for f in frames]
        fit = time_fit(masks, args.rounds)
        pipe = run_pipelines(frames, fps)
        result[name] = {"frames": len(frames), "fit": fit, "pipeline": pipe}
        print_table(f"{name}: {len(frames)} frames, ms per frame (ratio = old / new)", [
            ("row fit, wall", fit["ms"]["old"], fit["ms"]["new"]),
            ("row fit, CPU", fit["cpu_ms"]["old"], fit["cpu_ms"]["new"]),
            ("row fit, new cold path, wall", fit["ms"]["old"], fit["ms"]["new_cold"]),
            ("row fit, new cold path, CPU", fit["cpu_ms"]["old"], fit["cpu_ms"]["new_cold"]),
            ("pipeline 'fit' stage, wall", pipe["old"]["fit_ms"], pipe["new"]["fit_ms"]),
            ("whole image-space pipeline, wall", pipe["old"]["total_ms"], pipe["new"]["total_ms"]),
            ("whole image-space pipeline, CPU", pipe["old"]["total_cpu_ms"], pipe["new"]["total_cpu_ms"]),
        ])
        print(f"  new tracking paths: {fit['new_paths']}; tracked frames alone: wall p50/p99 "
              f"{fit['new_warm_only_ms']['p50']:.2f}/{fit['new_warm_only_ms']['p99']:.2f} ms, CPU p50/p99 "
              f"{fit['new_warm_only_cpu_ms']['p50']:.2f}/{fit['new_warm_only_cpu_ms']['p99']:.2f} ms")
        for k in ("old", "new"):
            p = pipe[k]
            print(f"  {k}: statuses {p['statuses']}, states {p['states']}, jitter {p['jitter_mm']:.2f} mm, "
                  f"mean offset {p['offset_mean_mm']:.1f} mm")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
