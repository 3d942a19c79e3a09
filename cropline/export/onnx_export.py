"""Export a cropline checkpoint to a TensorRT-ready, self-describing ONNX file.

    result = export_onnx("weights/tia-yolov5n-maize.pt", "tia.onnx", OnnxExportConfig(img_size=640))

What the file is (defaults):

* **static** ``1 × 3 × H × W`` float32 input ``images`` (RGB in ``[0, 1]``, letterboxed), one output ``output``
  ``(1, N, 5 + nc)`` (the head's decoded boxes, see :mod:`cropline.models.head`); NMS stays on the host;
* **opset 17** (any ``>= 13``), FP32 weights (``half=True`` writes an FP16 graph, FP16 input and output — build
  TensorRT FP16 engines from the FP32 file instead: FP16 ONNX files have been seen to give no detections);
* **simplified** (:mod:`cropline.export.simplify`: constants folded, Identities removed) and **checked**: the ONNX
  checker with full shape inference, and :func:`cropline.export.inspect.inspect_graph` must find no ScatterND and
  no dynamic Resize/Range for a static export;
* **metadata** (:class:`~cropline.detect.backends.metadata.ExportMetadata`): names, strides, input size, letterbox rule.

Exporter choice. torch 2.13 offers two. The TorchScript exporter (``dynamo=False``, the default here) writes the
requested opset directly and one self-contained file. The dynamo exporter always builds opset 18 and converts
down, and its down-converter has no adapter for ``Pad`` (used by the involution in TIA-YOLOv5's CFFI), so for
these models it cannot produce opset 17; it is available as ``exporter="dynamo"`` with ``opset >= 18``, and is
always called with ``external_data=False`` so that no ``.onnx.data`` side file appears.

``dynamic=True`` makes batch, height and width symbolic. The head then builds its grids from the input's shape
(Range nodes over run-time sizes), so a dynamic file is for ONNX Runtime, not for a static TensorRT engine.
"""

from __future__ import annotations

import copy
import hashlib
import io
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from cropline.detect.backends.metadata import ExportMetadata
from cropline.detect.nms import rect_input_hw
from cropline.errors import ConfigError, InputError
from cropline.export.inspect import GraphReport, inspect_graph
from cropline.export.metadata import write_onnx_metadata
from cropline.export.nms_plugin import EfficientNmsConfig, add_efficient_nms
from cropline.export.simplify import SimplifyReport, simplify_model
from cropline.fileio import atomic_path, check_writable

#: Lowest opset with the ops these models need in their export-friendly form (Split with an input, Resize-11+).
MIN_OPSET = 13
DEFAULT_OPSET = 17
#: The dynamo exporter's own opset; it cannot convert these graphs below it.
DYNAMO_MIN_OPSET = 18
INPUT_NAME, OUTPUT_NAME = "images", "output"

Exporter = Literal["torchscript", "dynamo"]


@dataclass(frozen=True)
class OnnxExportConfig:
    """How to export.

    Attributes:
        img_size: square input size in px (multiple of 32); ``None``: the checkpoint's training size.
        frame_hw: ``(H, W)`` of the camera's frames: export a *rectangular* static input instead, the one the
            rectangular letterbox makes of such frames at ``img_size`` (:func:`cropline.detect.nms.rect_input_hw`;
            856×480 at 416 → 416×256: 38 % fewer input pixels than 416×416, the same boxes).
        opset: ONNX opset (``>= 13``).
        dynamic: symbolic batch/height/width (see the module docstring).
        half: FP16 weights and activations (input and output become float16).
        simplify: fold constants and remove Identities (:mod:`cropline.export.simplify`).
        nms: put TensorRT's EfficientNMS plugin in the graph with these thresholds (``None``: NMS on the host).
        exporter: ``"torchscript"`` or ``"dynamo"``.
    """

    img_size: int | None = None
    frame_hw: tuple[int, int] | None = None
    opset: int = DEFAULT_OPSET
    dynamic: bool = False
    half: bool = False
    simplify: bool = True
    nms: EfficientNmsConfig | None = None
    exporter: Exporter = "torchscript"

    def __post_init__(self) -> None:
        if self.opset < MIN_OPSET:
            raise ConfigError(f"opset {self.opset} is too old; use {MIN_OPSET} or newer", field="--opset")
        if self.exporter not in ("torchscript", "dynamo"):
            raise ConfigError(f"unknown exporter {self.exporter!r}; expected 'torchscript' or 'dynamo'",
                              field="--exporter")
        if self.exporter == "dynamo" and self.opset < DYNAMO_MIN_OPSET:
            raise ConfigError(f"the dynamo exporter builds opset {DYNAMO_MIN_OPSET} and cannot convert these models "
                              f"down to {self.opset}", field="--opset",
                              hint=f"use --opset {DYNAMO_MIN_OPSET} or the default torchscript exporter")
        if self.dynamic and self.exporter == "dynamo":
            raise ConfigError("--dynamic is supported with the torchscript exporter only", field="--dynamic")
        if self.dynamic and self.nms is not None:
            raise ConfigError("the EfficientNMS graph is exported static (batch 1) only", field="--nms")
        if self.img_size is not None and (self.img_size <= 0 or self.img_size % 32):
            raise ConfigError(f"img_size must be a positive multiple of 32, got {self.img_size}", field="--img")
        if self.frame_hw is not None:
            if self.dynamic:
                raise ConfigError("conflicts with --dynamic (a rectangular export is static)",
                                  field="--frame-size")
            if len(self.frame_hw) != 2 or min(self.frame_hw) < 1:
                raise ConfigError(f"frame size must be two positive sides, got {self.frame_hw}", field="--frame-size")

    def input_hw(self, size: int) -> tuple[int, int]:
        """The graph's input ``(H, W)`` at ``size`` (the img_size, or the checkpoint's): square, or for frame_hw."""
        return rect_input_hw(self.frame_hw, size) if self.frame_hw is not None else (size, size)


@dataclass(frozen=True)
class OnnxExport:
    """What :func:`export_onnx` wrote.

    Attributes:
        path: the ONNX file.
        metadata: what is stored in it.
        graph: the deployment checks on the final graph.
        simplify: what the simplifier did (``None`` when off).
        warnings: exporter warnings worth showing (deprecations filtered out).
    """

    path: Path
    metadata: ExportMetadata
    graph: GraphReport
    simplify: SimplifyReport | None
    warnings: tuple[str, ...] = field(default_factory=tuple)


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _dynamic_grid_model(model):
    """A copy whose head rebuilds its grids from the traced input shape (``Detect._grid``'s eager path).

    Each constant grid is replaced by an empty one, which never matches a feature map's size, so the head takes
    the branch it uses for "another input size" and the tracer records that computation from the input's shape.
    """
    from cropline.models.head import make_grid

    model = copy.deepcopy(model)
    detect = model.detect
    for i in range(detect.num_levels):
        setattr(detect, f"grid_{i}", make_grid(0, 0))
    return model


def _torch_export(model, example, config: OnnxExportConfig) -> tuple[bytes, list[str]]:
    import torch

    caught: list[str] = []
    buffer = io.BytesIO()
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        if config.exporter == "torchscript":
            dynamic_axes = ({INPUT_NAME: {0: "batch", 2: "height", 3: "width"}, OUTPUT_NAME: {0: "batch", 1: "anchors"}}
                            if config.dynamic else None)
            torch.onnx.export(model, (example,), buffer, opset_version=config.opset, dynamo=False,
                              input_names=[INPUT_NAME], output_names=[OUTPUT_NAME], dynamic_axes=dynamic_axes,
                              do_constant_folding=True)
            data = buffer.getvalue()
        else:
            program = torch.onnx.export(model, (example,), None, opset_version=config.opset, dynamo=True,
                                        input_names=[INPUT_NAME], output_names=[OUTPUT_NAME], external_data=False,
                                        optimize=True, verbose=False)
            data = program.model_proto.SerializeToString()
    for w in seen:
        text = str(w.message)
        if not issubclass(w.category, DeprecationWarning | FutureWarning) and "deprecat" not in text.lower():
            caught.append(text.splitlines()[0][:200])
    return data, caught


def export_onnx(weights: str | Path, out_path: str | Path, config: OnnxExportConfig | None = None, *,
                force: bool = False) -> OnnxExport:
    """Export the checkpoint ``weights`` to ``out_path`` (written atomically; refuses to overwrite without ``force``).

    Raises :class:`~cropline.errors.InputError` for a bad checkpoint, and a ``CroplineError`` naming the problem
    when the graph fails the ONNX checker or, for a static export, the deployment checks.
    """
    import onnx
    import torch

    from cropline import __version__
    from cropline.errors import CroplineError
    from cropline.models.checkpoint import load_model
    from cropline.models.fuse import fuse_model

    config = config or OnnxExportConfig()
    out_path = Path(out_path)
    if out_path.suffix != ".onnx":
        raise InputError("the output should end in .onnx", path=out_path, field="--out")
    check_writable(out_path, force=force)
    model, spec = load_model(weights, config.img_size)
    size = config.img_size or spec.img_size
    hw = config.input_hw(size)
    model = fuse_model(model.float().eval())  # BatchNorm folded into the convolutions: fewer nodes, same outputs
    if config.dynamic:
        model = _dynamic_grid_model(model)
    example = torch.zeros(1, 3, *hw)
    if config.half:
        model, example = model.half(), example.half()
    with torch.no_grad():
        data, caught = _torch_export(model, example, config)
    proto = onnx.load_from_string(data)
    simplified = None
    if config.simplify:
        proto, simplified = simplify_model(proto)
    if config.nms is not None:
        proto = add_efficient_nms(proto, config.nms, num_classes=spec.num_classes)
    precision = "fp16" if config.half else "fp32"
    metadata = ExportMetadata(
        model=spec.name, names=spec.names, strides=tuple(int(s) for s in model.detect.strides), input_hw=hw,
        dynamic=config.dynamic, precision=precision, output="efficient_nms" if config.nms else "decoded",
        nms=config.nms.as_dict() if config.nms else {}, opset=config.opset, exporter=config.exporter,
        source={"file": Path(weights).name, "sha256": file_sha256(weights)},
        versions={"torch": torch.__version__, "onnx": onnx.__version__, "cropline": __version__})
    write_onnx_metadata(proto, metadata)
    proto.producer_name, proto.producer_version = "cropline", __version__
    proto.doc_string = (f"{spec.name} maize seedling detector ({precision}); input {INPUT_NAME} (1, 3, {hw[0]}, {hw[1]}) "
                        "RGB [0, 1] letterboxed; see metadata key 'cropline'")
    try:
        onnx.checker.check_model(proto, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as exc:
        raise CroplineError(f"the exported graph fails the ONNX checker: {str(exc).splitlines()[0]}",
                            path=out_path) from None
    report = inspect_graph(proto)
    problems = report.problems(require_static=not config.dynamic)
    if not config.dynamic and problems:
        raise CroplineError("the exported graph is not TensorRT-ready: " + "; ".join(problems), path=out_path,
                            hint="this is a bug in the model's export path; please report it")
    with atomic_path(out_path) as tmp:
        onnx.save(proto, str(tmp))
    return OnnxExport(out_path, metadata, report, simplified, tuple(dict.fromkeys(caught)))
