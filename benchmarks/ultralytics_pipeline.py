"""cropline's *whole* offset pipeline with a YOLO detector vs Ultralytics ``predict`` alone, on the same frames.

Issue 15's table: cropline's time from a frame to a filtered offset (detector + plant points + rows + filter),
divided by Ultralytics' time for only detecting (``YOLO.predict``), at 416 and 640, with cropline's network on
PyTorch and on ONNX Runtime (CPU), with a calibration (ground plane, 640×480 frames of the real maize video cut
to the paper D435's 640×480) and without (image-space rows, the real video's own 856×480 frames). The aim is a
ratio ≤ 0.8 in every cell. Every variant runs once per round, in turn, on consecutive frames (the pipelines keep
their state, as in a run), so the ratios compare like with like on a noisy shared machine.

Run it in the separate Ultralytics environment (AGPL; never a cropline dependency): set-up in
``benchmarks/ultralytics_compare.py``. Ultralytics' model is ``yolov5nu.yaml`` with random weights (nothing can be
downloaded here), which at conf 0.25 finds no boxes, so its NMS is free. cropline runs the shipped cab-camera
model ``weights/yolov5n-forward.pt`` (tens of boxes per frame, each going through NMS, plant points and the
row fit). Both take the frame as a BGR array, and both letterbox it themselves; cropline's ONNX is exported for each
camera's frame size (``cropline export --frame-size``: the rectangular input its torch path letterboxes to).

    .venv-ultralytics/bin/python benchmarks/ultralytics_pipeline.py --img 416 640 --threads 1   # the whole video
"""

# ruff: noqa: B023 - every closure is timed inside the loop iteration that made it
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pipeline_speed  # noqa: E402  (its frame reader)

REPO = Path(__file__).resolve().parents[1]
VIDEO = REPO.parent / "shared" / "data" / "maize_video" / "field_rows_856x480_60fps.mp4"
CALIB = REPO / "calibration" / "d435_paper.yaml"
WEIGHTS = REPO / "weights" / "yolov5n-forward.pt"


def read_video(n: int) -> list[np.ndarray]:
    out = pipeline_speed.read_frames(VIDEO, n)
    if not out:
        raise SystemExit(f"no frames in {VIDEO}: this benchmark needs ../shared/data/maize_video")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--img", nargs="+", type=int, default=[416, 640])
    ap.add_argument("--rounds", type=int, default=None,
                    help="frames timed after the warm-up (default: the rest of the video; a short window's median "
                         "depends on how many of its frames re-search the image for rows)")
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    import torch
    from ultralytics import YOLO
    from ultralytics.nn.tasks import DetectionModel

    from cropline.detect.backends import load_backend_detector
    from cropline.detect.yolo import YoloDetector
    from cropline.export.bench import fit_frame
    from cropline.export.onnx_export import OnnxExportConfig, export_onnx
    from cropline.geometry import load_camera_file
    from cropline.offset.image_space import ImageSpacePipeline
    from cropline.offset.pipeline import OffsetPipeline

    torch.set_num_threads(args.threads)
    cv2.setNumThreads(1)
    torch.manual_seed(0)
    wide = read_video(args.rounds + args.warmup if args.rounds is not None else 1 << 30)
    narrow = [fit_frame(f, 640, 480) for f in wide]
    camera = load_camera_file(CALIB).model()
    print(f"torch {torch.__version__}, OpenCV {cv2.__version__}, {args.threads} thread(s); {len(wide)} frames of "
          f"{VIDEO.name}; cropline: {WEIGHTS.name}, Ultralytics: yolov5nu (random weights), conf 0.25")
    tmp = Path(tempfile.mkdtemp(prefix="ul_pipeline_"))
    for size in args.img:
        ul = YOLO("yolov5nu.yaml", task="detect")
        ul.model = DetectionModel("yolov5nu.yaml", nc=1, verbose=False)
        ul.model.names = {0: "maize"}
        frames = {"calibrated": narrow, "image space": wide}
        torch_det = YoloDetector.from_checkpoint(WEIGHTS, img_size=size, threads=None)  # rect letterbox
        pipes = {("calibrated", "torch"): OffsetPipeline(torch_det, camera),
                 ("image space", "torch"): ImageSpacePipeline(torch_det)}
        for mode, fr in frames.items():
            # ONNX exported for this camera's frames (`cropline export --frame-size`): static, rectangular
            onnx = tmp / f"forward_{size}_{fr[0].shape[1]}x{fr[0].shape[0]}.onnx"
            export_onnx(WEIGHTS, onnx, OnnxExportConfig(img_size=size, frame_hw=fr[0].shape[:2]))
            det = load_backend_detector(onnx, backend="onnxruntime-cpu", img_size=size, threads=args.threads)
            pipes[(mode, "onnxruntime")] = (OffsetPipeline(det, camera) if mode == "calibrated"
                                            else ImageSpacePipeline(det))
        variants = {("ultralytics", "calibrated"): lambda k: ul.predict(narrow[k], imgsz=size, conf=0.25,
                                                                         device="cpu", verbose=False),
                    ("ultralytics", "image space"): lambda k: ul.predict(wide[k], imgsz=size, conf=0.25,
                                                                          device="cpu", verbose=False)}
        for (mode, backend), pipe in pipes.items():
            variants[(backend, mode)] = lambda k, pipe=pipe, mode=mode: pipe.process(frames[mode][k], k / 60.0, k)
        times = {v: [] for v in variants}
        boxes = {v: [] for v in variants}
        for k in range(len(wide)):
            order = list(variants.items())
            if k % 2:
                order.reverse()
            for name, fn in order:
                t0 = time.perf_counter()
                out = fn(k)
                ms = (time.perf_counter() - t0) * 1e3
                if k >= args.warmup:
                    times[name].append(ms)
                    boxes[name].append(len(out[0].boxes) if isinstance(out, list) else len(out.detections))
        print(f"\n{size} px | median ms (p90) | mean ms | boxes/frame | cropline ÷ Ultralytics: median (aim ≤ 0.8), "
              f"mean")
        for mode in ("calibrated", "image space"):
            base = statistics.median(times[("ultralytics", mode)])
            base_mean = statistics.fmean(times[("ultralytics", mode)])
            for who in ("ultralytics", "torch", "onnxruntime"):
                ts = times[(who, mode)]
                med = statistics.median(ts)
                ratio = "" if who == "ultralytics" else f"{med / base:.2f}, {statistics.fmean(ts) / base_mean:.2f}"
                label = "Ultralytics predict" if who == "ultralytics" else f"cropline pipeline, {who}"
                print(f"  {mode:<12} {label:<32} {med:8.2f} ({np.percentile(ts, 90):7.2f})  "
                      f"{statistics.fmean(ts):8.2f}  {np.mean(boxes[(who, mode)]):6.1f}  {ratio}")


if __name__ == "__main__":
    main()
