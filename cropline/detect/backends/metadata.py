"""What an exported model says about itself, read back at run time, so that a consumer needs no side file.

An exported ONNX (or a cropline TensorRT engine) carries one :class:`ExportMetadata`: the class names, the strides,
the input size, the letterbox rule that makes an image into the input, and what the output means. In an ONNX it
lives in ``metadata_props``: the key ``cropline`` holds the whole record as JSON (written by
:mod:`cropline.export.metadata`, which also repeats a few flat ultralytics-style keys).

Foreign YOLOv5-layout ONNX files (no ``cropline`` key) still load: :func:`metadata_from_graph` infers the input
size and class count from the graph and assumes YOLOv5's preprocessing.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Literal

from cropline.detect.nms import PAD_VALUE
from cropline.errors import ConfigError

METADATA_FORMAT = "cropline-export/1"
METADATA_KEY = "cropline"

#: ``decoded``: one ``(B, N, 5 + nc)`` tensor (cx, cy, w, h in input px, objectness, class probabilities), NMS on
#: the host. ``efficient_nms``: TensorRT's EfficientNMS plugin outputs (num_dets, det_boxes, det_scores,
#: det_classes), NMS in the graph.
OutputKind = Literal["decoded", "efficient_nms"]
Precision = Literal["fp32", "fp16", "int8"]


@dataclass(frozen=True)
class LetterboxRule:
    """How an image becomes the network input (what :func:`cropline.detect.nms.letterbox` and ``to_input_array`` do).

    Attributes:
        pad_value: grey level of the padding (YOLOv5's 114).
        centred: the resized image sits in the middle (padding split between both sides).
        scale_up: small images are enlarged to fill the input.
        channel_order: ``"RGB"``: the network sees RGB (OpenCV images are BGR and are flipped).
        input_scale: multiply uint8 values by this (``1/255``: inputs in ``[0, 1]``).
        layout: ``"NCHW"``.
    """

    pad_value: int = PAD_VALUE
    centred: bool = True
    scale_up: bool = True
    channel_order: str = "RGB"
    input_scale: float = 1.0 / 255.0
    layout: str = "NCHW"


@dataclass(frozen=True)
class ExportMetadata:
    """Everything a backend needs to run an exported model the way it was trained.

    Attributes:
        model: architecture name (``tia-yolov5n``, …).
        names: class names indexed by class id.
        strides: head strides in input pixels (8, 16, 32).
        input_hw: ``(H, W)`` the graph was exported for (the only size a static graph accepts).
        dynamic: batch, height and width are dynamic axes.
        precision: weights/activations of the graph (``fp32``; ``fp16`` for ``--half``; engines record theirs).
        output: see :data:`OutputKind`.
        letterbox: the preprocessing rule.
        nms: the EfficientNMS thresholds baked into an ``efficient_nms`` graph (``{}`` otherwise).
        opset: ONNX opset of the graph.
        exporter: ``torchscript`` or ``dynamo``.
        source: file name and sha256 of the checkpoint it came from.
        versions: library versions that made it (torch, onnx, cropline; tensorrt for engines).
    """

    model: str
    names: tuple[str, ...]
    strides: tuple[int, ...]
    input_hw: tuple[int, int]
    dynamic: bool = False
    precision: Precision = "fp32"
    output: OutputKind = "decoded"
    letterbox: LetterboxRule = field(default_factory=LetterboxRule)
    nms: dict = field(default_factory=dict)
    opset: int = 0
    exporter: str = ""
    source: dict = field(default_factory=dict)
    versions: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(str(n) for n in self.names))
        object.__setattr__(self, "strides", tuple(int(s) for s in self.strides))
        object.__setattr__(self, "input_hw", (int(self.input_hw[0]), int(self.input_hw[1])))
        if isinstance(self.letterbox, dict):
            object.__setattr__(self, "letterbox", LetterboxRule(**self.letterbox))
        if self.output not in ("decoded", "efficient_nms"):
            raise ConfigError(f"unknown output kind {self.output!r}; expected 'decoded' or 'efficient_nms'",
                              field="output")

    @property
    def stride(self) -> int:
        """The largest stride: input sizes must be multiples of it."""
        return max(self.strides)

    def to_json(self) -> str:
        data = dataclasses.asdict(self)
        data["format"] = METADATA_FORMAT
        return json.dumps(data, sort_keys=True)

    @classmethod
    def from_json(cls, text: str, *, where: str | None = None) -> ExportMetadata:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"model metadata is not valid JSON ({exc})", path=where, field=METADATA_KEY) from None
        if data.pop("format", None) != METADATA_FORMAT:
            raise ConfigError(f"model metadata is not {METADATA_FORMAT!r}", path=where, field=METADATA_KEY,
                              hint="re-export it with `cropline export`")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown metadata keys {unknown}", path=where, field=METADATA_KEY)
        return cls(**data)

    def replace(self, **changes) -> ExportMetadata:
        return dataclasses.replace(self, **changes)


def read_onnx_metadata(model, *, where: str | None = None) -> ExportMetadata | None:
    """The :class:`ExportMetadata` of a loaded ``onnx.ModelProto``, or ``None`` when it has none."""
    props = {p.key: p.value for p in model.metadata_props}
    if METADATA_KEY not in props:
        return None
    return ExportMetadata.from_json(props[METADATA_KEY], where=where)


def metadata_from_graph(input_shape: tuple, output_shape: tuple, *, where: str | None = None) -> ExportMetadata:
    """Best guess for a foreign YOLOv5-layout ONNX: ``(1, 3, H, W)`` in, ``(1, N, 5 + nc)`` out.

    Dynamic dimensions (strings or ``None``) fall back to 640. The class names become ``class0 …``.
    """
    if len(input_shape) != 4 or len(output_shape) != 3:
        raise ConfigError(f"not a YOLO-layout graph: input {input_shape}, output {output_shape}; expected "
                          "(1, 3, H, W) in and (1, N, 5 + nc) out", path=where)
    h, w = (d if isinstance(d, int) and d > 0 else 640 for d in input_shape[2:])
    dynamic = not all(isinstance(d, int) and d > 0 for d in input_shape)
    last = output_shape[2]
    if not isinstance(last, int) or last < 6:
        raise ConfigError(f"output's last axis is {last!r}; expected 5 + nc with nc >= 1", path=where)
    return ExportMetadata(model="unknown", names=tuple(f"class{i}" for i in range(last - 5)), strides=(8, 16, 32),
                          input_hw=(h, w), dynamic=dynamic)
