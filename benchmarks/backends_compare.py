"""PyTorch vs ONNX Runtime (and optionally OpenCV DNN), side by side in one process: model-only and full-pipeline
latency for yolov5n and tia-yolov5n at 320/416/640, reported as ratios measured in the same run.

Why this shape: these machines are shared and noisy (±30–50 % between repeats), so absolute numbers from separate
runs cannot be compared. Here every (model, size) is measured in ``--rounds`` rounds; in each round every backend
runs back to back (the order alternates between rounds), and the ratio torch / backend is taken *within* the round.
The table gives medians over rounds.

    python benchmarks/backends_compare.py --threads 2 --rounds 3 --out runs/bench/backends_compare.json

Weights: ``--weights NAME=PATH`` (repeatable) uses a trained checkpoint for a model; otherwise seeded random weights,
which find (almost) no plants, so the pipeline's post-detection stages are cheaper than in the field — the table's
``dets`` column says how many boxes per frame the pipeline saw. Frames: the real maize video from
``../shared/data`` when present (fitted to the D435 calibration's 640×480), else synthetic drone frames.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
VIDEO = REPO / ".." / "shared" / "data" / "maize_video" / "field_rows_856x480_60fps.mp4"
CALIB = REPO / "calibration" / "d435_paper.yaml"
MODELS = ("yolov5n", "tia-yolov5n")
SIZES = (320, 416, 640)


def load_frames(n: int, width: int, height: int) -> tuple[list[np.ndarray], str]:
    from cropline.export.bench import fit_frame, video_frames
    from cropline.export.checked import synthetic_check_images

    if VIDEO.is_file():
        frames = video_frames(VIDEO, width, height)
        return [next(frames)[0] for _ in range(n)], VIDEO.name
    return [fit_frame(im, width, height) for im in synthetic_check_images(n)], "synthetic drone images"


def time_model(detector, x: np.ndarray, runs: int) -> float:
    """Median ms of ``runs`` calls of the backend alone."""
    samples = []
    for _ in range(runs):
        t0 = time.perf_counter()
        detector.infer(x)
        samples.append((time.perf_counter() - t0) * 1000)
    return statistics.median(samples)


def time_pipeline(detector, camera, frames: list[np.ndarray]) -> tuple[float, float]:
    """Median ms per frame of the whole offset pipeline + hand-off, and mean detections per frame."""
    from cropline.control.transport import open_transport
    from cropline.offset.handoff import HandOff
    from cropline.offset.pipeline import OffsetPipeline

    pipeline = OffsetPipeline(detector, camera)
    transport = open_transport("memory:")
    handoff = HandOff(transport)
    samples, dets = [], []
    for k, frame in enumerate(frames):
        t0 = time.perf_counter()
        image = frame.copy()  # the capture: a frame grab from a buffer
        result = pipeline.process(image, k / 30.0, k)
        handoff(result)
        samples.append((time.perf_counter() - t0) * 1000)
        dets.append(len(result.detections))
    transport.close()
    return statistics.median(samples), float(np.mean(dets))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=list(MODELS))
    parser.add_argument("--sizes", nargs="+", type=int, default=list(SIZES))
    parser.add_argument("--backends", nargs="+", default=["torch", "onnxruntime-cpu"],
                        help="torch first (the ratios' numerator), then any of onnxruntime-cpu, opencv")
    parser.add_argument("--weights", action="append", default=[], help="NAME=PATH of a trained checkpoint")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--model-runs", type=int, default=10, help="timed model-only runs per round and backend")
    parser.add_argument("--frames", type=int, default=10, help="timed pipeline frames per round and backend")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--no-spin", action="store_true",
                        help="idle threads sleep instead of spinning, for torch (OMP_WAIT_POLICY=PASSIVE) and ONNX "
                             "Runtime alike: on a CPU shared with other jobs spinning threads fight for the cores")
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "bench" / "backends_compare.json")
    args = parser.parse_args(argv)
    if args.no_spin:
        import os

        if "torch" in sys.modules:
            parser.error("--no-spin must be set before torch is imported")
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"  # read by the OpenMP runtime when torch loads it

    import torch

    from cropline.detect.backends import load_backend_detector
    from cropline.export.bench import prepare_model
    from cropline.export.machine import machine_info
    from cropline.geometry import load_camera_file

    torch.set_num_threads(args.threads)
    weights = dict(item.split("=", 1) for item in args.weights)
    camera = load_camera_file(CALIB).model()
    w, h = camera.intrinsics.size
    frames, frame_source = load_frames(args.frames, w, h)
    machine = machine_info()
    print(f"machine: {machine.summary()}; threads {args.threads}; spinning {'off' if args.no_spin else 'on'}; "
          f"frames: {frame_source}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="cropline-compare-") as tmp:
        for name in args.models:
            for size in args.sizes:
                ckpt = prepare_model(weights.get(name, name), "torch", size, Path(tmp))
                detectors = {}
                for backend in args.backends:
                    path = prepare_model(str(ckpt), backend, size, Path(tmp))
                    detectors[backend] = load_backend_detector(path, backend=backend, img_size=size,
                                                               threads=args.threads, spin=not args.no_spin)
                _, x = detectors[args.backends[0]].preprocess(frames[0])
                for det in detectors.values():  # warm-up: first-run allocations, lazy kernels
                    time_model(det, x, args.warmup)
                model_ms = {b: [] for b in args.backends}
                pipe_ms = {b: [] for b in args.backends}
                dets = {}
                for r in range(args.rounds):
                    order = args.backends if r % 2 == 0 else args.backends[::-1]
                    for backend in order:
                        model_ms[backend].append(time_model(detectors[backend], x, args.model_runs))
                        ms, dets[backend] = time_pipeline(detectors[backend], camera, frames)
                        pipe_ms[backend].append(ms)
                base = args.backends[0]
                row = {"model": name, "size": size, "weights": weights.get(name, "random"),
                       "dets_per_frame": dets[base]}
                for backend in args.backends:
                    row[f"model_ms_{backend}"] = statistics.median(model_ms[backend])
                    row[f"pipeline_ms_{backend}"] = statistics.median(pipe_ms[backend])
                    if backend != base:
                        row[f"model_ratio_{base}/{backend}"] = statistics.median(
                            a / b for a, b in zip(model_ms[base], model_ms[backend], strict=True))
                        row[f"pipeline_ratio_{base}/{backend}"] = statistics.median(
                            a / b for a, b in zip(pipe_ms[base], pipe_ms[backend], strict=True))
                rows.append(row)
                print(json.dumps(row), flush=True)

    base = args.backends[0]
    print("\n| model | size | dets/frame | " + " | ".join(
        f"model ms {b} | pipeline ms {b}" for b in args.backends) + " | " + " | ".join(
        f"model {base}/{b} | pipeline {base}/{b}" for b in args.backends[1:]) + " |")
    print("|" + "---|" * (3 + 2 * len(args.backends) + 2 * (len(args.backends) - 1)))
    for row in rows:
        cells = [row["model"], str(row["size"]), f"{row['dets_per_frame']:.1f}"]
        for b in args.backends:
            cells += [f"{row[f'model_ms_{b}']:.1f}", f"{row[f'pipeline_ms_{b}']:.1f}"]
        for b in args.backends[1:]:
            cells += [f"{row[f'model_ratio_{base}/{b}']:.2f}×", f"{row[f'pipeline_ratio_{base}/{b}']:.2f}×"]
        print("| " + " | ".join(cells) + " |")
    from cropline.fileio import atomic_open

    with atomic_open(args.out, "w", encoding="utf-8") as fh:
        json.dump({"machine": machine.as_dict(), "threads": args.threads, "spin": not args.no_spin,
                   "rounds": args.rounds,
                   "frames": frame_source, "rows": rows}, fh, indent=2)
    print(f"\n-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
