"""The detector over any backend, and opening a model file (``.pt``, ``.onnx``, ``.engine``) with a backend."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from cropline.detect.backends.base import BACKENDS, InferenceBackend, NmsGraphOutput
from cropline.detect.backends.metadata import (
    ExportMetadata,
    LetterboxRule,
    metadata_from_graph,
    read_onnx_metadata,
)
from cropline.detect.base import Detections
from cropline.detect.nms import Letterbox, NmsConfig, letterbox, postprocess, to_input_array
from cropline.errors import ConfigError, InputError


class BackendDetector:
    """A :class:`~cropline.detect.base.Detector` over any :class:`InferenceBackend`.

    The three steps are public so that ``cropline bench`` can time them one by one; ``__call__`` is exactly
    ``postprocess(infer(preprocess(image)))``.

    Args:
        backend: the network runtime.
        metadata: the model's :class:`~cropline.detect.backends.metadata.ExportMetadata` (names, input size, letterbox).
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
        self._buffer: np.ndarray | None = None  # the input of __call__, reused frame to frame

    @property
    def name(self) -> str:
        return self.backend.name

    def preprocess(self, image_bgr: np.ndarray, out: np.ndarray | None = None) -> tuple[Letterbox, np.ndarray]:
        """BGR uint8 ``(H, W, 3)`` → the letterbox and the ``(1, 3, H_in, W_in)`` float32 input (written into
        ``out`` when it fits, see :func:`~cropline.detect.nms.to_input_array`)."""
        if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8:
            raise ValueError(f"{type(self).__name__}: expected a BGR uint8 (H, W, 3) image, got {image_bgr.dtype} "
                             f"{image_bgr.shape}")
        lb = letterbox(image_bgr, self.input_hw, pad_value=self.metadata.letterbox.pad_value)
        return lb, to_input_array(lb.image, out=out)

    def infer(self, input_nchw: np.ndarray) -> np.ndarray | NmsGraphOutput:
        return self.backend.run(input_nchw)

    def postprocess(self, raw: np.ndarray | NmsGraphOutput, lb: Letterbox) -> Detections:
        if isinstance(raw, NmsGraphOutput):
            n = int(raw.num_dets)
            return Detections(lb.to_original_xyxy(raw.xyxy_input_px[:n]), raw.score[:n].astype(np.float64),
                              raw.class_id[:n].astype(np.int64), self.names)
        return postprocess(raw[0], lb, self.nms, self.names)

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        lb, self._buffer = self.preprocess(image_bgr, out=self._buffer)
        return self.postprocess(self.infer(self._buffer), lb)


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
                 threads: int | None = None, spin: bool = True, device: str = "cpu",
                 input_hw: tuple[int, int] | None = None) -> tuple[InferenceBackend, ExportMetadata]:
    """Open ``path`` (``.pt``, ``.onnx`` or ``.engine``) with ``backend``; returns the backend and the model's metadata.

    A static graph accepts only its export size: an ``img_size`` that differs from its long side is an error
    (re-export instead). ``input_hw`` (torch only): run the checkpoint at this ``(H, W)`` input, e.g. a
    rectangular graph's, to compare the two.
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
        from cropline.detect.backends.torch_backend import TorchBackend

        tb = TorchBackend(path, img_size, device=device, threads=threads, input_hw=input_hw)
        meta = ExportMetadata(model=spec.name, names=spec.names, strides=(8, 16, 32), input_hw=tb.input_hw,
                              source={"file": path.name})
        return tb, meta
    if name == "tensorrt":
        if path.suffix != ".engine":
            raise InputError("the tensorrt backend runs .engine files", path=path, field="--backend",
                             hint="build one with `cropline export MODEL.onnx --format engine`, or use "
                                  "--backend onnxruntime-tensorrt for an .onnx")
        from cropline.detect.backends.tensorrt_backend import TensorRTBackend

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
        from cropline.detect.backends.opencv_backend import OpenCvBackend

        cv_backend = OpenCvBackend(path, threads=threads, target="cuda" if device.startswith("cuda") else "cpu")
        cv_backend.input_hw = meta.input_hw
        return cv_backend, meta
    providers = {"onnxruntime": None, "onnxruntime-cpu": ("cpu",), "onnxruntime-cuda": ("cuda",),
                 "onnxruntime-tensorrt": ("tensorrt",)}[name]
    if providers is None:  # auto: CUDA when this onnxruntime has it
        import onnxruntime as ort

        providers = ("cuda",) if "CUDAExecutionProvider" in ort.get_available_providers() else ("cpu",)
    from cropline.detect.backends.onnxruntime_backend import OnnxRuntimeBackend

    ort_backend = OnnxRuntimeBackend(path, providers=providers, threads=threads, spin=spin)
    ort_backend.input_hw = meta.input_hw  # a dynamic graph runs at the size asked for
    return ort_backend, meta


def _check_size(meta: ExportMetadata, img_size: int | None, path: Path) -> None:
    if img_size and not meta.dynamic and max(meta.input_hw) != img_size:
        raise InputError(f"this graph is static at {meta.input_hw[1]}x{meta.input_hw[0]}; it cannot run at {img_size}",
                         path=path, field="--img", hint=f"re-export with `cropline export ... --img {img_size}`")


def load_backend_detector(path: str | Path, backend: str | None = None, img_size: int | None = None,
                          conf_threshold: float = 0.25, *, iou_threshold: float = 0.45, max_det: int = 300,
                          threads: int | None = None, spin: bool = True, device: str = "cpu",
                          input_hw: tuple[int, int] | None = None) -> BackendDetector:
    """A detector for an exported model (what :func:`cropline.detect.factory.build_detector` calls).

    Args:
        path: ``.onnx`` or ``.engine`` (a ``.pt`` works too, through the torch backend).
        backend: ``None`` (by file type) or one of :data:`BACKENDS`.
        img_size: input size; must match a static graph (its long side).
        conf_threshold, iou_threshold, max_det: host NMS (:class:`~cropline.detect.nms.NmsConfig`).
        threads: CPU threads for the backend (see the module docstring).
        spin: let ONNX Runtime's idle threads spin (its default); ``False`` helps on a CPU shared with other work.
            (torch's OpenMP pool has the same choice, only through ``OMP_WAIT_POLICY=PASSIVE`` set before start.)
        input_hw: torch only, see :func:`open_backend`.
    """
    runtime, meta = open_backend(path, backend, img_size=img_size, threads=threads, spin=spin, device=device,
                                 input_hw=input_hw)
    nms = NmsConfig(conf_threshold=conf_threshold, iou_threshold=iou_threshold, max_det=max_det)
    return BackendDetector(runtime, meta, nms)
