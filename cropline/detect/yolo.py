"""The trained YOLO detector: a :class:`~cropline.detect.base.Detector` over a cropline checkpoint.

    detector = YoloDetector.from_checkpoint("weights/tia-yolov5n-maize.pt")
    detections = detector(image_bgr)          # Detections in original image pixels

Pipeline: :func:`~cropline.detect.nms.letterbox` → :func:`~cropline.detect.nms.to_input_array` (into a buffer
reused across frames) → torch model → :func:`~cropline.detect.nms.postprocess`. The ONNX/TensorRT backends reuse
the same functions, so all backends give the same boxes for the same network output.

What makes the torch path fast on a small CPU (ratios measured by ``benchmarks/yolo_speed.py``, see
docs/performance.md):

* **BatchNorm folded** into the convolutions at load (:func:`cropline.models.fuse.fuse_model`): same outputs to
  float rounding, one pass over the activations less per layer.
* **channels_last** on CPU (oneDNN's preferred layout for these convolutions).
* **Rectangular letterbox** (``rect=True``): the input is padded only to a multiple of the stride, as
  Ultralytics' ``predict`` does, so a 640 × 480 frame runs at 640 × 480 instead of 640 × 640 (exported ONNX and
  TensorRT graphs keep their static square shape; this is the torch path only).
* **A frozen TorchScript graph per input shape** on CPU (``jit``): once a shape has come
  :data:`JIT_AFTER_CALLS` times (a video's frames, a slicer's tiles), the model is traced at that shape and
  frozen (``torch.jit.freeze``: constants folded, convolutions fused with what follows); later calls of that shape
  run the frozen graph. 1.3× the eager channels_last speed on the 416×256 input of an 856×480 frame, one thread
  (``benchmarks/ultralytics_pipeline.py``). A single image never pays the trace; at most :data:`JIT_SHAPES`
  shapes are kept. Outputs equal the eager ones to float rounding. (TorchScript is deprecated upstream in favour
  of ``torch.compile``, which needs a C++ compiler at run time; a torch whose tracing fails stays eager.)
* **oneDNN Graph fusion** of that frozen graph (:data:`ONEDNN_FUSION`): a further 1.2× on the same input; the
  fused graph is checked against the eager output once, and the plain frozen graph is used where fusion fails or
  disagrees (another CPU architecture, another torch).
* **Threads**: see :data:`DEFAULT_THREADS_POLICY`.

Thread policy. ``threads="auto"`` (the default) sets torch's intra-op pool to :func:`default_torch_threads`: half
the CPUs this process may use, at least 1 and at most 4 — so a 2-core machine runs the network on one thread and
leaves the other core to capture, row fitting and everything else. Measured on the busy 2-core dev machine, two
intra-op threads whose idle OpenMP workers spin (libgomp's default ``OMP_WAIT_POLICY=ACTIVE`` behaviour) made
single calls take 2–15× the median when other processes ran; one thread had no such stalls. When you do run several
threads on a CPU shared with other work, start Python with ``OMP_WAIT_POLICY=PASSIVE`` (it must be set before
torch is imported; cropline does not change the environment for you). ``threads=None`` leaves torch's setting
alone; an integer sets it (process-wide: torch has no per-model pool).
"""

from __future__ import annotations

import contextlib
import copy
import os
import warnings
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import torch

from cropline.detect.base import Detections
from cropline.detect.nms import Letterbox, NmsConfig, letterbox, postprocess, to_input_array
from cropline.models.checkpoint import ModelSpec, load_model
from cropline.models.fuse import fuse_model
from cropline.models.yolo import YoloV5

#: Calls of one input shape before it gets a frozen graph (``jit``), and how many shapes keep theirs.
JIT_AFTER_CALLS = 3
JIT_SHAPES = 4
#: Optimise the frozen CPU graphs with oneDNN Graph fusion (convolution + SiLU + add fused into one kernel):
#: 13.1 → 10.8 ms for yolov5n at 416×256 on one thread (x86_64, torch 2.13; docs/performance.md, "Session 7").
ONEDNN_FUSION = True
#: A frozen graph is used only if its raw outputs (box pixels, scores) match the eager ones this closely.
JIT_MATCH_ATOL_PX = 1e-2

#: See the module docstring ("Thread policy").
DEFAULT_THREADS_POLICY = "auto: half the usable CPUs, 1 to 4 intra-op threads"


def default_torch_threads() -> int:
    """Intra-op threads for inference: half the CPUs this process may run on, clamped to ``[1, 4]``."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    return max(1, min(4, cpus // 2))


def apply_thread_policy(threads: int | Literal["auto"] | None) -> None:
    """Set torch's intra-op threads per the policy above (``None``: leave them)."""
    if threads is None:
        return
    n = default_torch_threads() if threads == "auto" else int(threads)
    if n >= 1 and torch.get_num_threads() != n:
        torch.set_num_threads(n)


#: Test-time flips :class:`YoloDetector` knows (its ``augment``).
AUGMENT_FLIPS = ("lr", "ud")


class YoloDetector:
    """Run a YOLOv5/TIA-YOLOv5 model on BGR ``uint8 (H, W, 3)`` images.

    Args:
        model: the network (eval mode is set here; with ``fuse`` a folded copy is used, ``model`` is untouched).
        names: class names.
        img_size: network input size in pixels (a multiple of 32): the longest side after letterboxing.
        nms: thresholds (:class:`~cropline.detect.nms.NmsConfig`).
        device: ``"cpu"`` or a CUDA device.
        rect: rectangular letterbox (pad to a multiple of the stride only); ``False``: a square ``img_size`` input.
        fuse: fold BatchNorm into the convolutions.
        channels_last: ``None``: on CPU only.
        jit: frozen TorchScript graphs per input shape (module docstring); ``None``: on CPU only.
        threads: ``"auto"`` (see the module docstring), an integer, or ``None`` (leave torch's setting).
        augment: test-time flips, any of ``"lr"`` (left–right) and ``"ud"`` (up–down): the network also runs on
            the flipped input, its boxes are flipped back, and all candidates go through one NMS (YOLOv5's
            ``--augment``, flips only). One more forward pass per flip. On maize_uav it lowered the val per-plot
            count error from 2.70 to 2.40 plants (``benchmarks/drone_counts.py --augment``).
    """

    def __init__(self, model: YoloV5, names: tuple[str, ...], img_size: int = 640, nms: NmsConfig | None = None,
                 device: str | torch.device = "cpu", *, rect: bool = True, fuse: bool = True,
                 channels_last: bool | None = None, threads: int | Literal["auto"] | None = "auto",
                 jit: bool | None = None, augment: tuple[str, ...] = ()) -> None:
        bad = [f for f in augment if f not in AUGMENT_FLIPS]
        if bad:
            raise ValueError(f"YoloDetector: unknown augment flip(s) {bad}; expected any of {AUGMENT_FLIPS}")
        self.augment = tuple(dict.fromkeys(augment))
        self.device = torch.device(device)
        self.jit = self.device.type == "cpu" if jit is None else bool(jit)
        self._graphs: OrderedDict[tuple[int, ...], torch.jit.ScriptModule | int] = OrderedDict()
        if channels_last is None:
            channels_last = self.device.type == "cpu"
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format
        if fuse and not getattr(model, "fused", False):
            model = fuse_model(copy.deepcopy(model))
        self.model = model.eval().to(self.device, memory_format=self.memory_format)
        self.names = tuple(names)
        self.img_size = int(img_size)
        self.nms = nms or NmsConfig()
        self.rect = bool(rect)
        self.stride = int(max(getattr(getattr(model, "detect", None), "strides", (32,))))
        self._buffer: np.ndarray | None = None
        self._rgb: np.ndarray | None = None
        self._hwc: np.ndarray | None = None
        apply_thread_policy(threads)

    @classmethod
    def from_checkpoint(cls, path: str | Path, img_size: int | None = None, nms: NmsConfig | None = None,
                        device: str | torch.device = "cpu", *, rect: bool = True, fuse: bool = True,
                        channels_last: bool | None = None, threads: int | Literal["auto"] | None = "auto",
                        jit: bool | None = None, augment: tuple[str, ...] = (), **nms_overrides) -> YoloDetector:
        """Load ``path`` (a ``.pt`` from ``cropline train``); ``img_size`` defaults to the training size."""
        model, spec = load_model(path, img_size)
        if fuse:
            model = fuse_model(model)  # our own copy: fold in place
        nms = replace(nms or NmsConfig(), **nms_overrides)
        return cls(model, spec.names, img_size or spec.img_size, nms, device, rect=rect, fuse=fuse,
                   channels_last=channels_last, threads=threads, jit=jit, augment=augment)

    def forward_input(self, input_nchw: np.ndarray) -> np.ndarray:
        """The raw decoded head output ``(B, N, 5 + nc)`` float32 for a ``(B, 3, H, W)`` float input in [0, 1]."""
        return self._forward(torch.from_numpy(input_nchw))

    def _forward(self, x: torch.Tensor) -> np.ndarray:
        x = x.to(self.device).contiguous(memory_format=self.memory_format)
        with torch.inference_mode():
            return self._network(x).float().cpu().numpy()

    def _network(self, x: torch.Tensor) -> torch.Tensor:
        """The model, or its frozen graph for ``x``'s shape once that shape is a regular (see ``jit``)."""
        if not self.jit:
            return self.model(x)
        key = tuple(x.shape)
        entry = self._graphs.get(key, 0)
        if isinstance(entry, int):
            if entry + 1 < JIT_AFTER_CALLS:
                self._graphs[key] = entry + 1
                return self.model(x)
            eager = self.model(x)
            entry, out = self._freeze(x, eager)
            if entry is None:  # a torch without (working) TorchScript: stay eager
                self.jit = False
                return eager
            self._graphs[key] = entry
            graphs = [k for k, v in self._graphs.items() if not isinstance(v, int)]
            if len(graphs) > JIT_SHAPES:
                del self._graphs[graphs[0]]
            return out
        self._graphs.move_to_end(key)
        return entry(x)

    def _freeze(self, x: torch.Tensor, eager: torch.Tensor) -> tuple[torch.jit.ScriptModule | None, torch.Tensor]:
        """The frozen graph of the model at ``x``'s shape and its output for ``x``; ``(None, eager)`` when
        TorchScript fails. With :data:`ONEDNN_FUSION` (CPU) the graph is first optimised with oneDNN Graph fusion
        on (the flag is global in torch, so it is on only while this graph is traced and profiled: the profiling
        executor compiles on the second call and keeps that plan); it is kept only if its output matches the
        eager ``eager`` within :data:`JIT_MATCH_ATOL_PX`, else the plain frozen graph is used."""
        fusion = [True, False] if ONEDNN_FUSION and self.device.type == "cpu" else [False]
        for fused in fusion:
            try:
                with _onednn_fusion() if fused else contextlib.nullcontext(), warnings.catch_warnings():
                    # the head's per-shape grid is a constant of this shape's graph
                    warnings.simplefilter("ignore", torch.jit.TracerWarning)
                    for kind in (DeprecationWarning, FutureWarning):  # TorchScript is frozen upstream, not gone
                        warnings.simplefilter("ignore", kind)
                    graph = torch.jit.freeze(torch.jit.trace(self.model, x, check_trace=False).eval())
                    for _ in range(2):  # profile, then compile: later calls run the compiled plan
                        out = graph(x)
            except Exception:  # noqa: BLE001 - this variant does not work on this torch/CPU
                continue
            if out.shape == eager.shape and float((out - eager).abs().max()) <= JIT_MATCH_ATOL_PX:
                return graph, out
        return None, eager

    def _letterbox(self, image_bgr: np.ndarray) -> Letterbox:
        if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8:
            raise ValueError(f"YoloDetector: expected a BGR uint8 (H, W, 3) image, got {image_bgr.dtype} "
                             f"{image_bgr.shape}")
        return letterbox(image_bgr, self.img_size, stride=self.stride if self.rect else None)

    def preprocess(self, image_bgr: np.ndarray):
        """The letterbox and the network input (a buffer reused by the next call) for one BGR image."""
        lb = self._letterbox(image_bgr)
        self._buffer = to_input_array(lb.image, out=self._buffer)
        return lb, self._buffer

    def _channels_last_input(self, letterboxed_bgr: np.ndarray) -> torch.Tensor:
        """The network input as a channels_last ``(1, 3, H, W)`` tensor over an ``(H, W, 3)`` float32 RGB buffer
        (reused): channels_last *is* the image's own pixel order, so this skips :func:`to_input_array`'s planar
        split and torch's copy back to channels_last (0.4 ms at 416×256). The same values (``uint8 / 255``)."""
        h, w = letterboxed_bgr.shape[:2]
        if self._rgb is None or self._rgb.shape != (h, w, 3):
            self._rgb = np.empty((h, w, 3), np.uint8)
            self._hwc = np.empty((h, w, 3), np.float32)
        cv2.cvtColor(letterboxed_bgr, cv2.COLOR_BGR2RGB, dst=self._rgb)
        np.divide(self._rgb, np.float32(255.0), out=self._hwc, casting="unsafe")
        return torch.from_numpy(self._hwc).permute(2, 0, 1).unsqueeze(0)

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        if self.memory_format == torch.channels_last:
            lb = self._letterbox(image_bgr)
            x = self._channels_last_input(lb.image)
        else:
            lb, x_np = self.preprocess(image_bgr)
            x = torch.from_numpy(x_np)
        prediction = self._forward(x)[0]
        if self.augment:
            prediction = np.concatenate([prediction, *(self._flipped(x, f) for f in self.augment)])
        return postprocess(prediction, lb, self.nms, self.names)

    def _flipped(self, x: torch.Tensor, flip: str) -> np.ndarray:
        """The head output for ``x`` flipped (``"lr"``: along its width, ``"ud"``: its height), its box centres
        flipped back into ``x``'s pixels (widths and heights are unchanged by a flip)."""
        axis = 3 if flip == "lr" else 2
        out = self._forward(torch.flip(x, [axis]))[0]
        col = 0 if flip == "lr" else 1
        out[:, col] = x.shape[axis] - out[:, col]
        return out


@contextlib.contextmanager
def _onednn_fusion() -> Iterator[None]:
    """torch's process-wide oneDNN Graph fusion flag on inside the block, restored after (also when the block
    raises); a torch without the flag raises here, before anything is traced."""
    before = torch.jit.onednn_fusion_enabled()
    torch.jit.enable_onednn_fusion(True)
    try:
        yield
    finally:
        torch.jit.enable_onednn_fusion(before)


def load_detector(path: str | Path, **kwargs) -> YoloDetector:
    """Shorthand for :meth:`YoloDetector.from_checkpoint` (what ``cropline offset --detector`` calls)."""
    return YoloDetector.from_checkpoint(path, **kwargs)


__all__ = ["DEFAULT_THREADS_POLICY", "ModelSpec", "YoloDetector", "apply_thread_policy", "default_torch_threads",
           "load_detector"]
