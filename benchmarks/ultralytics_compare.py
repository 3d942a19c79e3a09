"""cropline's full YOLO pipeline vs Ultralytics ``predict`` on the same frames, sizes and threads (CPU latency only).

Ultralytics is AGPL and must never enter cropline's environment (it needs torchvision, swaps torch for a CUDA
build and installs non-headless OpenCV), so this script runs in a separate, throwaway venv; nothing in cropline
or its tests imports it.

Setup (about 6 GB, mostly the CUDA torch wheel that the torchvision pairing needs; it runs on the CPU)::

    python3 -m venv .venv-ultralytics                                  # in the checkout (git-ignored)
    .venv-ultralytics/bin/pip install torch==2.14.1 torchvision==0.29.1   # one release pair (PITFALLS.md)
    .venv-ultralytics/bin/pip install ultralytics 'opencv-python-headless<5' numpy onnx onnxruntime
    .venv-ultralytics/bin/pip install --no-deps -e .                    # cropline itself, without touching torch
    .venv-ultralytics/bin/pip install click pyyaml scipy tqdm matplotlib pyserial pillow
    .venv-ultralytics/bin/python benchmarks/ultralytics_compare.py --img 416 640 --rounds 20 --threads 1

No weights can be downloaded here, so the Ultralytics model is built from ``yolov5nu.yaml`` with ``nc=1`` (random
weights). Random weights find no boxes at conf 0.25, which would make Ultralytics' NMS free; both sides are
therefore also timed at conf 0.001, where every candidate goes through NMS. cropline runs its ``yolov5n``
architecture twice: with random weights (same situation as Ultralytics) and with the shipped
``weights/yolov5n-maize.pt``. The heads differ (YOLOv5 anchors in cropline, the anchor-free v8 head in
``yolov5nu``), the backbone and neck are the same family and size; read the result as "is cropline's pipeline in
the same class", not as a model-vs-model race. Results: docs/performance.md.
"""

# ruff: noqa: B023 - every closure is timed inside the loop iteration that made it
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]


def frames(n=4, size_hw=(480, 640)):
    paths = sorted((REPO / "datasets" / "maize_uav" / "sample" / "images").glob("*.jpg"))
    out = []
    for i in range(n):
        img = cv2.imread(str(paths[i % len(paths)]))
        w = img.shape[0] * size_hw[1] // size_hw[0]
        x0 = (i * 97) % max(img.shape[1] - w, 1)
        out.append(cv2.resize(img[:, x0:x0 + w], (size_hw[1], size_hw[0])))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--img", nargs="+", type=int, default=[416, 640])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    import torch
    from ultralytics import YOLO
    from ultralytics.nn.tasks import DetectionModel

    from cropline.detect.nms import NmsConfig
    from cropline.detect.yolo import YoloDetector
    from cropline.models import build_model

    torch.set_num_threads(args.threads)
    cv2.setNumThreads(1)
    torch.manual_seed(0)
    imgs = frames()
    print(f"torch {torch.__version__}, OpenCV {cv2.__version__}, {args.threads} thread(s)")
    for size in args.img:
        ul = YOLO("yolov5nu.yaml", task="detect")
        ul.model = DetectionModel("yolov5nu.yaml", nc=1, verbose=False)
        ul.model.names = {0: "maize"}
        rand = YoloDetector(build_model("yolov5n", num_classes=1, img_size=size), ("maize",), size, threads=None)
        shipped = YoloDetector.from_checkpoint(REPO / "weights" / "yolov5n-maize.pt", img_size=size, threads=None)
        for conf in (0.25, 0.001):
            nms = NmsConfig(conf_threshold=conf)
            rand.nms = shipped.nms = nms
            i = [0]

            def nxt():
                i[0] = (i[0] + 1) % len(imgs)
                return imgs[i[0]]

            variants = {
                "ultralytics predict yolov5nu (random)": lambda: ul.predict(nxt(), imgsz=size, conf=conf, device="cpu",
                                                                            verbose=False),
                "cropline yolov5n (random)": lambda: rand(nxt()),
                "cropline yolov5n-maize (shipped)": lambda: shipped(nxt()),
            }
            for fn in variants.values():  # warm-up (Ultralytics builds its predictor on the first call)
                fn(), fn()
            times = {k: [] for k in variants}
            boxes = {k: [] for k in variants}
            for _ in range(args.rounds):
                for name, fn in variants.items():
                    t0 = time.perf_counter()
                    out = fn()
                    times[name].append((time.perf_counter() - t0) * 1e3)
                    boxes[name].append(len(out[0].boxes) if isinstance(out, list) else len(out))
            base = statistics.median(times["ultralytics predict yolov5nu (random)"])
            print(f"\n640x480 frames -> {size}, conf {conf}")
            for name, ts in times.items():
                med = statistics.median(ts)
                print(f"  {name:<40} median {med:8.2f} ms  p90 {np.percentile(ts, 90):8.2f} ms  "
                      f"Ultralytics/this {base / med:5.2f}x  boxes/frame {np.mean(boxes[name]):7.1f}")


if __name__ == "__main__":
    main()
