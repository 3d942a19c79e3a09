"""Inference backends behind one interface, and the detector that runs any of them.

    detector = load_backend_detector("tia.onnx", backend="onnxruntime", threads=2)
    detections = detector(image_bgr)

Every backend maps the same input to the same output:

    (1, 3, H, W) float32 RGB in [0, 1]  →  (1, N, 5 + nc) float32  (cx, cy, w, h input px, objectness, class probs)

and :class:`BackendDetector` wraps it between the *shared* pre- and post-processing of :mod:`cropline.detect.nms`
(``letterbox`` → ``to_input_array`` → backend → ``postprocess``), so PyTorch, ONNX Runtime, OpenCV DNN and TensorRT
differ only in the arithmetic of the network itself. Backends:

========================  ============================================================================
``torch``                 the checkpoint through :class:`cropline.detect.yolo.YoloDetector` (``channels_last``)
``onnxruntime``           ONNX Runtime; the CUDA execution provider when installed, else CPU
``onnxruntime-cpu/-cuda``  one execution provider explicitly
``onnxruntime-tensorrt``  ONNX Runtime's TensorRT execution provider (FP16, engine cache beside the ONNX)
``opencv``                ``cv2.dnn`` (CPU; CUDA target when OpenCV was built with it)
``tensorrt``              a ``.engine`` from :mod:`cropline.export.tensorrt` (needs ``tensorrt``)
========================  ============================================================================

Zero-copy: ONNX Runtime runs through an I/O binding whose input is the caller's array and whose output is a buffer
allocated once per session (so :meth:`InferenceBackend.run`'s result is overwritten by the next call — copy it to
keep it); torch wraps the array with ``torch.from_numpy``. Threads: ``threads`` sets ONNX Runtime's intra-op pool
for that session; for torch and OpenCV it sets the process-wide pool (``torch.set_num_threads``,
``cv2.setNumThreads``), which is the only knob they have.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from cropline.detect.base import Detections
from cropline.detect.nms import Letterbox, NmsConfig, letterbox, postprocess, to_input_array
from cropline.errors import ConfigError, DependencyError, InputError
from cropline.export.metadata import ExportMetadata, LetterboxRule, metadata_from_graph, read_onnx_metadata

BACKENDS = ("torch", "onnxruntime", "onnxruntime-cpu", "onnxruntime-cuda", "onnxruntime-tensorrt", "opencv",
            "tensorrt")
_ORT_PROVIDERS = {"cpu": "CPUExecutionProvider", "cuda": "CUDAExecutionProvider",
                  "tensorrt": "TensorrtExecutionProvider"}
ORT_GPU_HINT = ("install onnxruntime-gpu (x86 + CUDA), or on a Jetson the onnxruntime-gpu wheel for your JetPack "
                "from the Jetson Zoo (see docs/jetson.md)")


@dataclass(frozen=True)
class NmsGraphOutput:
    """The four outputs of a graph with TensorRT's EfficientNMS plugin (see :mod:`cropline.export.nms_plugin`).

    Attributes:
        num_dets: valid rows in the arrays below.
        xyxy_input_px: ``(K, 4)`` float32 box corners in input pixels.
        score: ``(K,)`` float32.
        class_id: ``(K,)`` int32.
    """

    num_dets: int
    xyxy_input_px: np.ndarray
    score: np.ndarray
    class_id: np.ndarray


class InferenceBackend(Protocol):
    """One network runtime.

    Attributes:
        name: backend name (one of :data:`BACKENDS`, with the execution provider for ONNX Runtime).
        input_hw: the input size it accepts, ``(H, W)``.
    """

    name: str
    input_hw: tuple[int, int]

    def run(self, input_nchw: np.ndarray) -> np.ndarray | NmsGraphOutput:
        """``(1, 3, H, W)`` float32 in ``[0, 1]`` → ``(1, N, 5 + nc)`` float32 (or the NMS graph's outputs)."""
        ...


class TorchBackend:
    """The PyTorch model of a checkpoint, through :class:`~cropline.detect.yolo.YoloDetector`'s forward path."""

    def __init__(self, weights: str | Path, img_size: int | None = None, *, device: str = "cpu",
                 threads: int | None = None) -> None:
        import torch

        from cropline.detect.yolo import YoloDetector

        if threads:
            torch.set_num_threads(int(threads))
        self.detector = YoloDetector.from_checkpoint(weights, img_size=img_size, device=device)
        size = self.detector.img_size
        self.input_hw = (size, size)
        self.name = "torch" if device == "cpu" else f"torch-{device}"
        self.names = self.detector.names
        self.model_name = ""

    def run(self, input_nchw: np.ndarray) -> np.ndarray:
        return self.detector.forward_input(input_nchw)


def _ort_input_dtype(type_name: str) -> np.dtype:
    return np.dtype(np.float16) if type_name == "tensor(float16)" else np.dtype(np.float32)


class OnnxRuntimeBackend:
    """An ONNX file in ONNX Runtime with one or more execution providers, run through an I/O binding."""

    def __init__(self, path: str | Path, *, providers: tuple[str, ...] = ("cpu",), threads: int | None = None,
                 spin: bool = True, cache_dir: str | Path | None = None) -> None:
        import onnxruntime as ort

        path = Path(path)
        available = ort.get_available_providers()
        chosen = []
        for p in providers:
            if p not in _ORT_PROVIDERS:
                raise InputError(f"unknown ONNX Runtime provider {p!r}; expected one of {sorted(_ORT_PROVIDERS)}",
                                 field="--backend")
            full = _ORT_PROVIDERS[p]
            if full not in available:
                raise DependencyError(f"ONNX Runtime here has no {full} (available: {', '.join(available)})",
                                      hint=ORT_GPU_HINT)
            if p == "tensorrt":
                cache = Path(cache_dir) if cache_dir else path.parent
                chosen.append((full, {"trt_fp16_enable": True, "trt_engine_cache_enable": True,
                                      "trt_engine_cache_path": str(cache)}))
            else:
                chosen.append(full)
        if "CPUExecutionProvider" not in [c if isinstance(c, str) else c[0] for c in chosen]:
            chosen.append("CPUExecutionProvider")  # fallback for nodes a GPU provider does not take
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.inter_op_num_threads = 1
        if threads:
            options.intra_op_num_threads = int(threads)
        if not spin:  # idle pool threads sleep instead of spinning: faster on a CPU shared with other work
            options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(path), sess_options=options, providers=chosen)
        except Exception as exc:  # ORT raises its own exception types; name the file and the reason
            raise InputError(f"ONNX Runtime cannot load this model: {str(exc).splitlines()[0][:300]}",
                             path=path) from None
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(outputs) != 1:
            names = [o.name for o in outputs]
            hint = "an EfficientNMS graph runs on TensorRT only (--backend tensorrt)" if len(outputs) == 4 else None
            raise InputError(f"expected one input and one decoded output, got {len(inputs)} and {names}",
                             path=path, hint=hint)
        self.input_name, self.output_name = inputs[0].name, outputs[0].name
        self.input_dtype = _ort_input_dtype(inputs[0].type)
        shape = inputs[0].shape
        self.input_hw = tuple(d if isinstance(d, int) else 0 for d in shape[2:4])
        self.static = all(isinstance(d, int) and d > 0 for d in (*shape, *outputs[0].shape))
        used = self.session.get_providers()
        self.name = "onnxruntime-" + "+".join(p.replace("ExecutionProvider", "").lower() for p in used[:1])
        self.providers = tuple(used)
        self._binding = self.session.io_binding()
        self._out = None
        if self.static:
            out_dtype = _ort_input_dtype(outputs[0].type)
            self._out = np.empty(outputs[0].shape, dtype=out_dtype)
            self._binding.bind_ortvalue_output(self.output_name, ort.OrtValue.ortvalue_from_numpy(self._out))
        else:
            self._binding.bind_output(self.output_name)

    def run(self, input_nchw: np.ndarray) -> np.ndarray:
        x = input_nchw if input_nchw.dtype == self.input_dtype else input_nchw.astype(self.input_dtype)
        self._binding.bind_cpu_input(self.input_name, np.ascontiguousarray(x))
        self.session.run_with_iobinding(self._binding)
        out = self._out if self._out is not None else self._binding.copy_outputs_to_cpu()[0]
        return out if out.dtype == np.float32 else out.astype(np.float32)


class OpenCvBackend:
    """An ONNX file in OpenCV's DNN module (the CPU path unless ``target="cuda"`` and OpenCV has CUDA)."""

    def __init__(self, path: str | Path, *, threads: int | None = None, target: str = "cpu") -> None:
        import cv2

        path = Path(path)
        if threads:
            cv2.setNumThreads(int(threads))
        try:
            self.net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as exc:
            lines = [ln for ln in str(exc).splitlines() if ln.strip()]
            raise InputError(f"OpenCV DNN cannot load this graph: {lines[-1].strip()[:300] if lines else exc}",
                             path=path, hint="OpenCV DNN needs a static (non --dynamic) graph") from None
        if target == "cuda":
            self.net.setPreferableBackend(cv2.dnn.DNN_BACKEND_CUDA)
            self.net.setPreferableTarget(cv2.dnn.DNN_TARGET_CUDA)
        else:
            self.net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
            self.net.setPreferableTarget(cv2.dnn.DNN_TARGET_CPU)
        self.name = f"opencv-{target}"
        self.input_hw = (0, 0)  # set by the loader from the metadata
        self.output_names = self.net.getUnconnectedOutLayersNames()

    def run(self, input_nchw: np.ndarray) -> np.ndarray:
        self.net.setInput(np.ascontiguousarray(input_nchw, dtype=np.float32))
        out = self.net.forward(self.output_names[0]) if len(self.output_names) == 1 else self.net.forward()
        return np.asarray(out, dtype=np.float32)


class BackendDetector:
    """A :class:`~cropline.detect.base.Detector` over any :class:`InferenceBackend`.

    The three steps are public so that ``cropline bench`` can time them one by one; ``__call__`` is exactly
    ``postprocess(infer(preprocess(image)))``.

    Args:
        backend: the network runtime.
        metadata: the model's :class:`~cropline.export.metadata.ExportMetadata` (names, input size, letterbox).
        nms: host NMS thresholds (ignored for an EfficientNMS graph, whose thresholds are in the graph).
    """

    def __init__(self, backend: InferenceBackend, metadata: ExportMetadata, nms: NmsConfig | None = None) -> None:
        if metadata.letterbox != replace(LetterboxRule(), pad_value=metadata.letterbox.pad_value):
            raise ConfigError(f"unsupported preprocessing {metadata.letterbox}; cropline letterboxes, flips BGR to "
                              "RGB and scales by 1/255", field="letterbox")
        self.backend = backend
        self.metadata = metadata
        self.names = metadata.names
        self.input_hw = metadata.input_hw
        self.nms = nms or NmsConfig()

    @property
    def name(self) -> str:
        return self.backend.name

    def preprocess(self, image_bgr: np.ndarray) -> tuple[Letterbox, np.ndarray]:
        """BGR uint8 ``(H, W, 3)`` → the letterbox and the ``(1, 3, H_in, W_in)`` float32 input."""
        if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8:
            raise ValueError(f"{type(self).__name__}: expected a BGR uint8 (H, W, 3) image, got {image_bgr.dtype} "
                             f"{image_bgr.shape}")
        lb = letterbox(image_bgr, self.input_hw, pad_value=self.metadata.letterbox.pad_value)
        return lb, to_input_array(lb.image)

    def infer(self, input_nchw: np.ndarray) -> np.ndarray | NmsGraphOutput:
        return self.backend.run(input_nchw)

    def postprocess(self, raw: np.ndarray | NmsGraphOutput, lb: Letterbox) -> Detections:
        if isinstance(raw, NmsGraphOutput):
            n = int(raw.num_dets)
            return Detections(lb.to_original_xyxy(raw.xyxy_input_px[:n]), raw.score[:n].astype(np.float64),
                              raw.class_id[:n].astype(np.int64), self.names)
        return postprocess(raw[0], lb, self.nms, self.names)

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        lb, x = self.preprocess(image_bgr)
        return self.postprocess(self.infer(x), lb)


def onnx_metadata(path: str | Path) -> ExportMetadata:
    """The metadata of an ONNX file: cropline's own record, or a guess from the graph for a foreign file."""
    import onnx

    path = Path(path)
    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as exc:
        raise InputError(f"not a readable ONNX file ({type(exc).__name__})", path=path) from None
    meta = read_onnx_metadata(model, where=str(path))
    if meta is not None:
        return meta

    def dims(vi) -> tuple:
        return tuple(d.dim_value if d.HasField("dim_value") else d.dim_param for d in vi.type.tensor_type.shape.dim)

    init = {i.name for i in model.graph.initializer}
    inputs = [i for i in model.graph.input if i.name not in init]
    if len(inputs) != 1 or len(model.graph.output) != 1:
        raise ConfigError("has no cropline metadata and is not a one-input, one-output YOLO graph", path=path,
                          hint="export it with `cropline export`")
    return metadata_from_graph(dims(inputs[0]), dims(model.graph.output[0]), where=str(path))


def resolve_backend_name(path: Path, backend: str | None) -> str:
    """The backend for a file when none is named: ``.pt`` → torch, ``.engine`` → tensorrt, ``.onnx`` → onnxruntime."""
    if backend is None:
        return {".pt": "torch", ".engine": "tensorrt"}.get(path.suffix, "onnxruntime")
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}", field="--backend")
    return backend


def open_backend(path: str | Path, backend: str | None = None, *, img_size: int | None = None,
                 threads: int | None = None, spin: bool = True, device: str = "cpu"
                 ) -> tuple[InferenceBackend, ExportMetadata]:
    """Open ``path`` (``.pt``, ``.onnx`` or ``.engine``) with ``backend``; returns the backend and the model's metadata.

    A static graph accepts only its export size: an ``img_size`` that differs is an error (re-export instead).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("no such model file", path=path)
    name = resolve_backend_name(path, backend)
    if name == "torch":
        if path.suffix != ".pt":
            raise InputError("the torch backend runs checkpoints (.pt); for .onnx use onnxruntime or opencv",
                             path=path, field="--backend")
        from cropline.models.checkpoint import read_checkpoint

        spec, _ = read_checkpoint(path)
        tb = TorchBackend(path, img_size, device=device, threads=threads)
        meta = ExportMetadata(model=spec.name, names=spec.names, strides=(8, 16, 32), input_hw=tb.input_hw,
                              source={"file": path.name})
        return tb, meta
    if name == "tensorrt":
        if path.suffix != ".engine":
            raise InputError("the tensorrt backend runs .engine files", path=path, field="--backend",
                             hint="build one with `cropline export MODEL.onnx --format engine`, or use "
                                  "--backend onnxruntime-tensorrt for an .onnx")
        from cropline.export.tensorrt import TensorRTBackend

        trt_backend = TensorRTBackend(path)
        _check_size(trt_backend.metadata, img_size, path)
        return trt_backend, trt_backend.metadata
    if path.suffix != ".onnx":
        raise InputError(f"the {name} backend runs .onnx files", path=path, field="--backend")
    meta = onnx_metadata(path)
    if meta.output == "efficient_nms":
        raise InputError("this ONNX has TensorRT's EfficientNMS plugin in the graph, which only TensorRT can run",
                         path=path, hint="use --backend tensorrt, or export without --nms")
    if meta.dynamic and img_size:
        meta = meta.replace(input_hw=(img_size, img_size))
    _check_size(meta, img_size, path)
    if name == "opencv":
        cv_backend = OpenCvBackend(path, threads=threads, target="cuda" if device.startswith("cuda") else "cpu")
        cv_backend.input_hw = meta.input_hw
        return cv_backend, meta
    providers = {"onnxruntime": None, "onnxruntime-cpu": ("cpu",), "onnxruntime-cuda": ("cuda",),
                 "onnxruntime-tensorrt": ("tensorrt",)}[name]
    if providers is None:  # auto: CUDA when this onnxruntime has it
        import onnxruntime as ort

        providers = ("cuda",) if "CUDAExecutionProvider" in ort.get_available_providers() else ("cpu",)
    ort_backend = OnnxRuntimeBackend(path, providers=providers, threads=threads, spin=spin)
    ort_backend.input_hw = meta.input_hw  # a dynamic graph runs at the size asked for
    return ort_backend, meta


def _check_size(meta: ExportMetadata, img_size: int | None, path: Path) -> None:
    if img_size and not meta.dynamic and meta.input_hw != (img_size, img_size):
        raise InputError(f"this graph is static at {meta.input_hw[1]}x{meta.input_hw[0]}; it cannot run at {img_size}",
                         path=path, field="--img", hint=f"re-export with `cropline export ... --img {img_size}`")


def load_backend_detector(path: str | Path, backend: str | None = None, img_size: int | None = None,
                          conf_threshold: float = 0.25, *, iou_threshold: float = 0.45, max_det: int = 300,
                          threads: int | None = None, spin: bool = True, device: str = "cpu") -> BackendDetector:
    """A detector for an exported model (what :func:`cropline.detect.factory.build_detector` calls).

    Args:
        path: ``.onnx`` or ``.engine`` (a ``.pt`` works too, through the torch backend).
        backend: ``None`` (by file type) or one of :data:`BACKENDS`.
        img_size: input size; must match a static graph.
        conf_threshold, iou_threshold, max_det: host NMS (:class:`~cropline.detect.nms.NmsConfig`).
        threads: CPU threads for the backend (see the module docstring).
        spin: let ONNX Runtime's idle threads spin (its default); ``False`` helps on a CPU shared with other work.
            (torch's OpenMP pool has the same choice, only through ``OMP_WAIT_POLICY=PASSIVE`` set before start.)
    """
    runtime, meta = open_backend(path, backend, img_size=img_size, threads=threads, spin=spin, device=device)
    nms = NmsConfig(conf_threshold=conf_threshold, iou_threshold=iou_threshold, max_det=max_det)
    return BackendDetector(runtime, meta, nms)
