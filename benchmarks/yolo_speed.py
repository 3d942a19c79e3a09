"""YOLO path speed, before/after, on this CPU: NMS, preprocessing, BN folding, channels_last, rect letterbox, threads.

    .venv/bin/python benchmarks/yolo_speed.py                       # all sections, shipped yolov5n-maize
    .venv/bin/python benchmarks/yolo_speed.py --sections nms,pre --rounds 30
    .venv/bin/python benchmarks/yolo_speed.py --sections map --data runs/datasets/maize_uav/dataset.yaml

Each comparison runs its variants *interleaved* (A B C, A B C, ...) in one process so that the machine's load
drifts over all of them alike, and reports medians and the ratio to the first ("old") variant. The shared dev
machines are noisy (±30–50 % between repeated runs; PITFALLS.md): read the ratios, not the milliseconds.

Sections:

``nms``      the old torch N × N backend (copied here), ``cv2.dnn.NMSBoxesBatched`` and the new numpy
             sort-and-sweep, on 300 boxes and on 4,032 candidates (memory: the old one built 1.2 GB there)
``pre``      letterbox + numpy transpose (old) vs letterbox + OpenCV plane split into a reused buffer (new)
``model``    torch forward: plain (BN, contiguous, square) → BN folded → + channels_last → + rect letterbox
``pipeline`` the whole detector call, old settings vs new, torch and ONNX Runtime (square static graph)
``threads``  subprocesses: 1 vs 2 intra-op threads, with and without ``OMP_WAIT_POLICY=PASSIVE`` (median, p90, max)
``map``      mAP@0.5 and mAP@0.5:0.95 on a dataset split, rect vs square letterbox (``--data``; ``cropline dataset
             build-maize-uav`` makes one)

Nothing here is imported by cropline or the tests. Results of a run are in docs/performance.md.
"""

# ruff: noqa: B023 - every closure is timed inside the loop iteration that made it
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------------- old implementations
def old_nms_torch(xyxy, score, class_id, iou_threshold):
    """The torch backend as it was before this change (an N × N IoU matrix), for the comparison only."""
    import torch

    boxes = torch.from_numpy(xyxy)
    span = float(boxes.max() - boxes.min()) + 1.0 if len(boxes) else 1.0
    boxes = boxes - boxes.min() + torch.from_numpy(class_id).double()[:, None] * span
    order = torch.argsort(torch.from_numpy(score), descending=True, stable=True)
    boxes = boxes[order]
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    lt = torch.maximum(boxes[:, None, :2], boxes[None, :, :2])
    rb = torch.minimum(boxes[:, None, 2:], boxes[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(dim=2)
    iou = inter / (area[:, None] + area[None, :] - inter).clamp(min=1e-12)
    suppressed = torch.zeros(len(boxes), dtype=torch.bool)
    keep = []
    for i in range(len(boxes)):
        if suppressed[i]:
            continue
        keep.append(i)
        suppressed |= iou[i] > iou_threshold
    keep = order[keep].numpy().astype(np.int64)
    return keep[np.argsort(-score[keep], kind="stable")]


def old_to_input_array(letterboxed_bgr):
    rgb = letterboxed_bgr[:, :, ::-1].transpose(2, 0, 1)
    return np.ascontiguousarray(rgb, dtype=np.float32)[None] / 255.0


# ------------------------------------------------------------------------------------------------------ helpers
def interleaved(variants: dict, rounds: int, warmup: int = 2) -> dict[str, list[float]]:
    """Run ``variants`` (name → zero-arg callable) round-robin; per-call wall times in ms."""
    for _ in range(warmup):
        for fn in variants.values():
            fn()
    times = {k: [] for k in variants}
    for _ in range(rounds):
        for name, fn in variants.items():
            t0 = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t0) * 1e3)
    return times


def report(title: str, times: dict[str, list[float]], out: dict) -> None:
    base = statistics.median(next(iter(times.values())))
    print(f"\n{title}")
    rows = {}
    for name, ts in times.items():
        med = statistics.median(ts)
        p90 = float(np.percentile(ts, 90))
        rows[name] = {"median_ms": round(med, 3), "p90_ms": round(p90, 3), "ratio_vs_first": round(base / med, 2)}
        print(f"  {name:<44} median {med:8.3f} ms   p90 {p90:8.3f} ms   {base / med:6.2f}x")
    out[title] = rows


def frames(size_hw=(480, 640), n=4) -> list[np.ndarray]:
    """Camera-sized BGR frames made from the shipped maize_uav sample (real plants, resized)."""
    paths = sorted((REPO / "datasets" / "maize_uav" / "sample" / "images").glob("*.jpg"))
    out = []
    for i in range(n):
        img = cv2.imread(str(paths[i % len(paths)]))
        x0 = (i * 97) % max(img.shape[1] - img.shape[0] * size_hw[1] // size_hw[0], 1)
        crop = img[:, x0:x0 + img.shape[0] * size_hw[1] // size_hw[0]]
        out.append(cv2.resize(crop, (size_hw[1], size_hw[0]), interpolation=cv2.INTER_LINEAR))
    return out


# ----------------------------------------------------------------------------------------------------- sections
def section_nms(args, out) -> None:
    from cropline.detect.nms import nms

    rng = np.random.default_rng(0)
    for n, label in ((300, "300 boxes at 640"), (4032, "4,032 candidates at 640")):
        xy = rng.uniform(0, 600, (n, 2))
        boxes = np.column_stack((xy, xy + rng.uniform(6, 60, (n, 2))))
        score, cls = rng.uniform(0, 1, n), np.zeros(n, np.int64)
        ref = old_nms_torch(boxes, score, cls, 0.45)[:300]
        assert nms(boxes, score, cls, 0.45).tolist() == ref.tolist()
        variants = {"old torch N x N": lambda b=boxes, s=score, c=cls: old_nms_torch(b, s, c, 0.45),
                    "opencv NMSBoxesBatched": lambda b=boxes, s=score, c=cls: nms(b, s, c, 0.45, backend="opencv"),
                    "new numpy sort-and-sweep": lambda b=boxes, s=score, c=cls: nms(b, s, c, 0.45)}
        report(f"NMS, {label} (same kept boxes)", interleaved(variants, args.rounds if n < 1000 else 5), out)
    # The real dense case: the shipped model's conf-0.001 candidates (mAP evaluation) on a 640 x 480 frame at 640.
    from cropline.detect.nms import decode_candidates

    det = _detectors(args.weights[0], 640, conf_threshold=0.001)
    lb, x = det.preprocess(frames()[0])
    boxes, score, cls = decode_candidates(det.forward_input(x)[0], 0.001)
    variants = {"old torch N x N": lambda: old_nms_torch(boxes, score, cls, 0.45)[:300],
                "opencv NMSBoxesBatched": lambda: nms(boxes, score, cls, 0.45, backend="opencv"),
                "new numpy sort-and-sweep": lambda: nms(boxes, score, cls, 0.45)}
    if len(boxes) > 6000:  # the old backend's N x N matrix would not fit: leave it out
        variants.pop("old torch N x N")
    assert nms(boxes, score, cls, 0.45).tolist() == nms(boxes, score, cls, 0.45, backend="opencv").tolist()
    report(f"NMS, {Path(args.weights[0]).stem} conf 0.001 at 640: {len(boxes)} candidates, max_det 300",
           interleaved(variants, 5, warmup=1), out)


def section_pre(args, out) -> None:
    from cropline.detect.nms import letterbox, to_input_array

    for size in args.img:
        imgs = frames()
        buf = [None]

        def new(img=imgs[0], size=size):
            lb = letterbox(img, size)
            buf[0] = to_input_array(lb.image, out=buf[0])

        def old(img=imgs[0], size=size):
            old_to_input_array(letterbox(img, size).image)

        def rect(img=imgs[0], size=size):
            lb = letterbox(img, size, stride=32)
            buf[0] = to_input_array(lb.image, out=buf[0])

        assert np.array_equal(old_to_input_array(letterbox(imgs[0], size).image),
                              to_input_array(letterbox(imgs[0], size).image))
        report(f"preprocessing 640x480 -> {size}", interleaved(
            {"old: letterbox + numpy transpose": old, "new: letterbox + cv2.split into buffer": new,
             "new + rect letterbox": rect}, args.rounds), out)


def _detectors(weights, size, **kw):
    from cropline.detect.yolo import YoloDetector

    return YoloDetector.from_checkpoint(weights, img_size=size, threads=None, **kw)


def section_model(args, out) -> None:
    import torch

    from cropline.detect.nms import letterbox, to_input_array

    torch.set_num_threads(args.threads)
    for weights in args.weights:
        for size in args.img:
            img = frames()[0]
            x_sq = to_input_array(letterbox(img, size).image)
            x_rect = to_input_array(letterbox(img, size, stride=32).image)
            plain = _detectors(weights, size, fuse=False, channels_last=False, rect=False)
            fused = _detectors(weights, size, channels_last=False, rect=False)
            fused_cl = _detectors(weights, size, rect=False)
            variants = {"plain (BN, contiguous, square)": lambda: plain.forward_input(x_sq),
                        "BN folded": lambda: fused.forward_input(x_sq),
                        "BN folded + channels_last": lambda: fused_cl.forward_input(x_sq),
                        "BN folded + channels_last + rect": lambda: fused_cl.forward_input(x_rect),
                        "BN folded + rect (contiguous)": lambda: fused.forward_input(x_rect)}
            diff = np.abs(plain.forward_input(x_sq) - fused_cl.forward_input(x_sq)).max()
            print(f"  (max |plain - folded+channels_last| raw output: {diff:.2e})")
            report(f"torch forward {Path(weights).stem} {size} (input {x_sq.shape[2:]} / rect {x_rect.shape[2:]}, "
                   f"{args.threads} thread)", interleaved(variants, args.rounds), out)


def section_pipeline(args, out) -> None:
    import torch

    from cropline.detect.backends import load_backend_detector
    from cropline.detect.nms import NmsConfig, letterbox, postprocess
    from cropline.export.onnx_export import OnnxExportConfig, export_onnx

    torch.set_num_threads(args.threads)
    tmp = Path(tempfile.mkdtemp(prefix="yolo_speed_"))
    for weights in args.weights:
        for size in args.img:
            imgs = frames()
            plain = _detectors(weights, size, fuse=False, channels_last=False, rect=False, conf_threshold=0.25)
            new = _detectors(weights, size, conf_threshold=0.25)
            old_cfg = NmsConfig(backend="opencv")

            def old_call(img, det=plain):  # the pipeline as it was: old preprocessing, opencv NMS
                lb = letterbox(img, size)
                return postprocess(det.forward_input(old_to_input_array(lb.image))[0], lb, old_cfg, det.names)

            onnx = export_onnx(weights, tmp / f"{Path(weights).stem}_{size}.onnx", OnnxExportConfig(img_size=size),
                               force=True).path
            ort = load_backend_detector(onnx, backend="onnxruntime", threads=args.threads, spin=False)
            i = [0]

            def nxt():
                i[0] = (i[0] + 1) % len(imgs)
                return imgs[i[0]]

            variants = {"torch old (BN, contiguous, square, opencv NMS)": lambda: old_call(nxt()),
                        "torch new (folded, channels_last, rect, numpy NMS)": lambda: new(nxt()),
                        "onnxruntime new (square static graph)": lambda: ort(nxt())}
            a, b = old_call(imgs[0]), new(imgs[0])
            print(f"  ({Path(weights).stem} {size}: old {len(a)} boxes, new {len(b)} boxes on frame 0)")
            report(f"full detector call {Path(weights).stem} 640x480 -> {size}, {args.threads} thread",
                   interleaved(variants, args.rounds), out)


_THREAD_CHILD = r"""
import json, sys, time, numpy as np, torch
from cropline.detect.yolo import YoloDetector
threads, weights, size, n = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
det = YoloDetector.from_checkpoint(weights, img_size=size, threads=threads)
img = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
for _ in range(3): det(img)
ts = []
for _ in range(n):
    t0 = time.perf_counter(); det(img); ts.append((time.perf_counter() - t0) * 1e3)
print(json.dumps(ts))
"""


def section_threads(args, out) -> None:
    weights, size = args.weights[0], max(args.img)
    configs = [(1, None), (2, None), (2, "PASSIVE"), (1, "PASSIVE")]
    times = {f"{t} thread(s), OMP_WAIT_POLICY={p or 'default'}": [] for t, p in configs}
    for _ in range(args.processes):  # interleave whole processes too
        for (t, policy), name in zip(configs, times, strict=True):
            env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OMP_WAIT_POLICY")}
            if policy:
                env["OMP_WAIT_POLICY"] = policy
            res = subprocess.run([sys.executable, "-c", _THREAD_CHILD, str(t), str(weights), str(size),
                                  str(args.rounds)], capture_output=True, text=True, env=env, check=True)
            times[name].extend(json.loads(res.stdout.strip().splitlines()[-1]))
    report(f"threads: full detector call at {size}, {args.processes} processes x {args.rounds} calls", times, out)
    for name, ts in times.items():
        print(f"  {name:<44} max {max(ts):8.1f} ms")
        out[list(out)[-1]][name]["max_ms"] = round(max(ts), 1)


def section_map(args, out) -> None:
    from cropline.datasets.formats import label_path_for_image, read_yolo_labels
    from cropline.datasets.layout import load_dataset_yaml
    from cropline.detect.nms import NmsConfig
    from cropline.detect.yolo import YoloDetector
    from cropline.engine.evaluate import DetectionEvaluator

    if not args.data:
        print("\nmap: skipped (no --data)")
        return
    spec = load_dataset_yaml(args.data)
    images = spec.images(args.split)
    nms = NmsConfig(conf_threshold=0.001, iou_threshold=0.6)
    rows = {}
    print(f"\nmAP on {args.data} [{args.split}], {len(images)} images")
    for weights in args.weights:
        for size in args.map_img:
            for rect in (False, True):
                det = YoloDetector.from_checkpoint(weights, img_size=size, nms=nms, rect=rect, threads=None)
                ev = DetectionEvaluator(det.names)
                for path in images:
                    img = cv2.imread(str(path))
                    h, w = img.shape[:2]
                    gt_cls, gt_xywhn = read_yolo_labels(label_path_for_image(path))
                    gt = np.column_stack(((gt_xywhn[:, 0] - gt_xywhn[:, 2] / 2) * w, (gt_xywhn[:, 1] - gt_xywhn[:, 3] / 2) * h,
                                          (gt_xywhn[:, 0] + gt_xywhn[:, 2] / 2) * w, (gt_xywhn[:, 1] + gt_xywhn[:, 3] / 2) * h))
                    d = det(img)
                    ev.process(d.xyxy_px, d.confidence, d.class_id, gt, gt_cls)
                m = ev.evaluate()
                key = f"{Path(weights).stem} {size} {'rect' if rect else 'square'}"
                rows[key] = {"map50": round(m.map50, 4), "map50_95": round(m.map50_95, 4)}
                print(f"  {key:<40} mAP50 {m.map50:.4f}  mAP50-95 {m.map50_95:.4f}")
    out[f"mAP {args.split}"] = rows


SECTIONS = {"nms": section_nms, "pre": section_pre, "model": section_model, "pipeline": section_pipeline,
            "threads": section_threads, "map": section_map}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", nargs="+", default=[str(REPO / "weights" / "yolov5n-maize.pt")])
    ap.add_argument("--img", nargs="+", type=int, default=[416, 640])
    ap.add_argument("--map-img", nargs="+", type=int, default=[256, 416])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--processes", type=int, default=3, help="threads section: processes per configuration")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--sections", default="nms,pre,model,pipeline,threads,map")
    ap.add_argument("--data", default=None, help="dataset YAML for the map section")
    ap.add_argument("--split", default="test")
    ap.add_argument("--json", default=None, help="write the results here")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    out: dict = {"machine": {"cpus": os.cpu_count(), "opencv": cv2.__version__}}
    for name in args.sections.split(","):
        SECTIONS[name](args, out)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
