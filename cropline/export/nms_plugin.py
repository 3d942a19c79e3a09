"""NMS inside the graph, in the form of TensorRT's ``EfficientNMS_TRT`` plugin (opt-in: ``cropline export --nms``).

Why opt-in: NMS on the host (:mod:`cropline.detect.nms`) is identical across every backend and costs well under a
millisecond for a few hundred candidates; the plugin saves a device→host copy of the ``(1, N, 5 + nc)`` tensor on
a Jetson, but only TensorRT can run the result (ONNX Runtime and OpenCV have no kernel for it).

Graph surgery on the decoded ONNX (the same wiring as YOLOv7's ``--end2end`` export)::

    output (1, N, 5 + nc) ─ Slice[0:4] ─────────────────────── boxes  (1, N, 4)  cx, cy, w, h input px
                          ├ Slice[4:5] ┐
                          └ Slice[5:]  ┴ Mul ───────────────── scores (1, N, nc) objectness × class prob
    TRT::EfficientNMS_TRT(boxes, scores; box_coding=1 (centre-size), class-aware, score_activation=0)
        → num_dets (1, 1) int32, det_boxes (1, K, 4) float32 (x1, y1, x2, y2 input px),
          det_scores (1, K) float32, det_classes (1, K) int32

The node lives in the custom domain ``TRT`` (what the TensorRT ONNX parser maps to its plugin registry), so the
ONNX checker accepts the graph without knowing the op. The plugin drops candidates at or below
``score_threshold`` before NMS, like :func:`cropline.detect.nms.decode_candidates` does with ``conf_threshold``.
"""

from __future__ import annotations

from dataclasses import dataclass

PLUGIN_DOMAIN = "TRT"
PLUGIN_OP = "EfficientNMS_TRT"
PLUGIN_VERSION = "1"
#: EfficientNMS box encodings: 0 corners (x1, y1, x2, y2), 1 centre-size (cx, cy, w, h) — the head's layout.
BOX_CODING_CENTRE_SIZE = 1
#: Names of the four outputs, in the plugin's order.
NMS_OUTPUTS = ("num_dets", "det_boxes", "det_scores", "det_classes")


@dataclass(frozen=True)
class EfficientNmsConfig:
    """The plugin's thresholds, fixed at export time.

    Attributes:
        score_threshold: minimum objectness × class probability (like ``NmsConfig.conf_threshold``).
        iou_threshold: class-aware NMS IoU.
        max_det: at most this many boxes per image (the static size ``K`` of the outputs).
    """

    score_threshold: float = 0.25
    iou_threshold: float = 0.45
    max_det: int = 300

    def __post_init__(self) -> None:
        if not 0.0 <= self.score_threshold < 1.0 or not 0.0 < self.iou_threshold <= 1.0 or self.max_det < 1:
            raise ValueError(f"EfficientNmsConfig: need score in [0, 1), IoU in (0, 1], max_det >= 1; got {self}")

    def as_dict(self) -> dict:
        return {"score_threshold": self.score_threshold, "iou_threshold": self.iou_threshold, "max_det": self.max_det}


def add_efficient_nms(model, config: EfficientNmsConfig, *, num_classes: int):
    """Append the plugin after the decoded output of ``model`` (an ``onnx.ModelProto``, batch 1); returns a copy."""
    import numpy as np
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    model = onnx.ModelProto.FromString(model.SerializeToString())
    graph = model.graph
    if len(graph.output) != 1:
        raise ValueError(f"add_efficient_nms: expected one decoded output, got {len(graph.output)}")
    decoded = graph.output[0].name
    elem = graph.output[0].type.tensor_type.elem_type

    def const(name: str, values) -> str:
        graph.initializer.append(numpy_helper.from_array(np.asarray(values, dtype=np.int64), f"nms/{name}"))
        return f"nms/{name}"

    axes = const("axes", [2])
    nodes = [
        helper.make_node("Slice", [decoded, const("box_start", [0]), const("box_end", [4]), axes], ["nms/boxes"],
                         name="nms/slice_boxes"),
        helper.make_node("Slice", [decoded, const("obj_start", [4]), const("obj_end", [5]), axes], ["nms/obj"],
                         name="nms/slice_obj"),
        helper.make_node("Slice", [decoded, const("cls_start", [5]), const("cls_end", [5 + num_classes]), axes],
                         ["nms/cls"], name="nms/slice_cls"),
        helper.make_node("Mul", ["nms/obj", "nms/cls"], ["nms/scores"], name="nms/scores"),
    ]
    boxes, scores = "nms/boxes", "nms/scores"
    if elem != TensorProto.FLOAT:  # the plugin's float32 path is the one every TensorRT version has
        nodes += [helper.make_node("Cast", [boxes], ["nms/boxes_f32"], to=TensorProto.FLOAT, name="nms/cast_boxes"),
                  helper.make_node("Cast", [scores], ["nms/scores_f32"], to=TensorProto.FLOAT,
                                   name="nms/cast_scores")]
        boxes, scores = "nms/boxes_f32", "nms/scores_f32"
    nodes.append(helper.make_node(
        PLUGIN_OP, [boxes, scores], list(NMS_OUTPUTS), name="nms/efficient_nms", domain=PLUGIN_DOMAIN,
        background_class=-1, box_coding=BOX_CODING_CENTRE_SIZE, iou_threshold=float(config.iou_threshold),
        max_output_boxes=int(config.max_det), plugin_version=PLUGIN_VERSION, score_activation=0,
        score_threshold=float(config.score_threshold)))
    graph.node.extend(nodes)
    k = int(config.max_det)
    del graph.output[:]
    graph.output.extend([
        helper.make_tensor_value_info("num_dets", TensorProto.INT32, [1, 1]),
        helper.make_tensor_value_info("det_boxes", TensorProto.FLOAT, [1, k, 4]),
        helper.make_tensor_value_info("det_scores", TensorProto.FLOAT, [1, k]),
        helper.make_tensor_value_info("det_classes", TensorProto.INT32, [1, k]),
    ])
    if not any(o.domain == PLUGIN_DOMAIN for o in model.opset_import):
        model.opset_import.append(helper.make_opsetid(PLUGIN_DOMAIN, 1))
    return model
