"""The classical pipeline at a reduced working resolution (``cropline offset --work-scale``): speed and accuracy.

``ClassicalDetector(work_scale=s)`` segments an area-resized copy of each frame and maps the plants back; the
plant points are measured on the working mask too. It is opt-in (the detections are not the full frame's), so
this benchmark puts both numbers side by side, per scale, on the same frames:

* the ground-plane pipeline on ``benchmarks/pipeline_speed.py``'s rendered 640×480 drives (rendered into
  ``--drives`` if missing): raw and filtered offset RMSE against the renderer's truth, lost frames;
* the image-space pipeline on the real maize video (856×480, when ``../shared/data/maize_video`` is present):
  frames tracking and jitter (frame-to-frame std of the filtered offset, as ``cropline offset`` reports it);
* this thread's CPU time per frame (p50 / p99 over all frames of a group), the scales interleaved frame by frame
  so that load changes hit them alike. OpenCV and NumPy run one thread.

    python benchmarks/work_scale.py                     # scales 1 and 0.5
    python benchmarks/work_scale.py --scales 1 0.75 0.5 --frames 60
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pipeline_speed  # noqa: E402  (its drives and video)

from cropline.detect.classical import ClassicalDetector  # noqa: E402
from cropline.geometry import load_camera_file  # noqa: E402
from cropline.offset.image_space import ImageSpacePipeline  # noqa: E402
from cropline.offset.pipeline import OffsetPipeline, PipelineConfig  # noqa: E402
from cropline.synth.drive import read_ground_truth  # noqa: E402


def run_group(frames: list[np.ndarray], make, scales: list[float], truth: np.ndarray | None, fps: float) -> dict:
    """Every scale's pipeline over ``frames``, interleaved frame by frame; errors against ``truth`` (mm) if any."""
    pipes = {s: make(ClassicalDetector(work_scale=s)) for s in scales}
    out = {s: {"cpu_ms": [], "raw": [], "filtered": [], "tracking": 0} for s in scales}
    for i, img in enumerate(frames):
        for s in scales:
            c0 = time.thread_time()
            r = pipes[s].process(img, i / fps, i)
            rec = out[s]
            rec["cpu_ms"].append((time.thread_time() - c0) * 1000)
            rec["raw"].append(r.measurement.offset_mm if r.measurement is not None else np.nan)
            rec["filtered"].append(r.output.offset_mm)
            rec["tracking"] += r.output.state == "tracking"
    for rec in out.values():
        raw, fil = np.array(rec["raw"]), np.array(rec["filtered"])
        rec["lost"] = int(np.count_nonzero(~np.isfinite(raw)))
        if truth is not None:
            rec["raw_rmse"] = float(np.sqrt(np.nanmean((raw - truth) ** 2)))
            rec["filtered_rmse"] = float(np.sqrt(np.nanmean((fil - truth) ** 2)))
        rec["jitter"] = float(np.nanstd(np.diff(fil)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.5])
    ap.add_argument("--frames", type=int, default=None, help="at most this many frames per drive")
    ap.add_argument("--drives", type=Path, default=pipeline_speed.ROOT / "runs" / "pipeline_speed_drives")
    ap.add_argument("--no-video", action="store_true")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    pipeline_speed.render_drives(args.drives, 4.0, 1)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; OpenCV "
          f"{cv2.__version__}; thread CPU time, scales interleaved frame by frame")
    cpu = {s: {"calib": [], "flat": []} for s in args.scales}
    head = " | ".join(f"{s:g}: raw / filtered RMSE mm, lost" for s in args.scales)
    print(f"| drive (640×480, calibrated) | {head} |\n|---|" + "---|" * len(args.scales))
    for name, kind, video, speed in pipeline_speed.cases(args.drives, with_video=False):
        if kind != "calib":
            continue
        frames = pipeline_speed.read_frames(video, args.frames)
        gt = read_ground_truth(video.parent / "ground_truth.csv")
        cam = load_camera_file(video.parent / "camera.yaml")
        cfg = PipelineConfig(speed_mps=speed, implement_xy_tractor_mm=tuple(cam.implement_xy_tractor_mm))
        res = run_group(frames, lambda det, cam=cam, cfg=cfg: OffsetPipeline(det, cam.model(), cfg), args.scales,
                        gt["offset_mm"][:len(frames)], 30.0)
        cells = []
        for s in args.scales:
            r = res[s]
            cpu[s]["calib"] += r["cpu_ms"]
            cells.append(f"{r['raw_rmse']:.1f} / {r['filtered_rmse']:.1f}, {r['lost']}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    if not args.no_video and pipeline_speed.VIDEO.exists():
        frames = pipeline_speed.read_frames(pipeline_speed.VIDEO, args.frames)
        res = run_group(frames, ImageSpacePipeline, args.scales, None, 60.0)
        cells = [f"tracking {res[s]['tracking']} / {len(frames)}, jitter {res[s]['jitter']:.1f} mm"
                 for s in args.scales]
        print("| real video 856×480, image space | " + " | ".join(cells) + " |")
        for s in args.scales:
            cpu[s]["flat"] += res[s]["cpu_ms"]
    print("\n| scale | 640×480 calibrated: CPU p50 / p99 ms (FPS) | 856×480 real video: p50 / p99 ms (FPS) |\n|---|---|---|")
    for s in args.scales:
        cells = []
        for group in ("calib", "flat"):
            c = np.array(cpu[s][group])
            cells.append(f"{np.median(c):.2f} / {np.percentile(c, 99):.2f} ({1000 / np.median(c):.0f})" if len(c)
                         else "—")
        print(f"| {s:g} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
