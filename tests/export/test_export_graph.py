"""The exported graph: TensorRT-ready (no ScatterND, no dynamic Resize/Range, static input), self-describing,
simplified without changing a number — and the inspector really flags the patterns it looks for."""

from __future__ import annotations

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto, helper, numpy_helper

from cropline.detect.backends.metadata import ExportMetadata, read_onnx_metadata
from cropline.detect.nms import PAD_VALUE
from cropline.errors import ConfigError
from cropline.export.inspect import inspect_graph
from cropline.export.nms_plugin import NMS_OUTPUTS, PLUGIN_DOMAIN, PLUGIN_OP
from cropline.export.onnx_export import OnnxExportConfig, export_onnx
from cropline.export.simplify import simplify_model

SIZE = 128  # the size conftest's exports use


@pytest.mark.parametrize("which", ["tia_onnx", "v5_onnx"])
def test_static_export_is_tensorrt_ready(which, request):
    result = request.getfixturevalue(which)
    model = onnx.load(str(result.path))
    onnx.checker.check_model(model, full_check=True)
    report = inspect_graph(model)
    ops = {n.op_type for n in model.graph.node}
    assert "ScatterND" not in ops and report.scatter_nd == ()
    assert report.dynamic_resize == () and report.dynamic_range == () and "Range" not in ops
    assert report.unfolded_resize == ()  # every Resize's scales is an initializer after simplification
    assert report.static_input and report.inputs[0].shape == (1, 3, SIZE, SIZE)
    assert report.outputs[0].shape == (1, 3 * ((SIZE // 8) ** 2 + (SIZE // 16) ** 2 + (SIZE // 32) ** 2), 6)
    assert report.dynamic_tensors == 0 and report.problems() == []
    assert report.opset == 17
    assert not (ops & {"Constant", "Identity", "Shape", "ConstantOfShape"})  # folded away


def test_tia_graph_has_its_modules_in_export_friendly_form(tia_onnx):
    """TIA-YOLOv5's parts survive export as plain ops: attention as MatMul/Softmax, involution as Pad + slices."""
    counts = tia_onnx.graph.op_counts
    assert counts.get("MatMul", 0) >= 3 and counts.get("Softmax", 0) >= 1  # C3TR + ASFF
    assert counts.get("Pad", 0) == 4  # one per CFFI involution
    assert "Im2Col" not in counts and tia_onnx.graph.unsupported == ()


def test_metadata_tells_a_consumer_everything(tia_onnx, tia_checkpoint):
    meta = read_onnx_metadata(onnx.load(str(tia_onnx.path)))
    assert meta == tia_onnx.metadata
    assert meta.model == "tia-yolov5n" and meta.names == ("maize",) and meta.strides == (8, 16, 32)
    assert meta.input_hw == (SIZE, SIZE) and not meta.dynamic and meta.precision == "fp32"
    assert meta.letterbox.pad_value == PAD_VALUE and meta.letterbox.channel_order == "RGB"
    assert meta.output == "decoded" and meta.source["file"] == tia_checkpoint.name
    props = {p.key: p.value for p in onnx.load(str(tia_onnx.path)).metadata_props}
    assert props["stride"] == "32" and props["imgsz"] == f"[{SIZE}, {SIZE}]" and '"maize"' in props["names"]
    with pytest.raises(ConfigError, match="not 'cropline-export/1'"):
        ExportMetadata.from_json('{"format": "other"}')


def test_simplifier_changes_no_number(v5_checkpoint, export_dir):
    raw = export_onnx(v5_checkpoint, export_dir / "raw.onnx", OnnxExportConfig(simplify=False))
    model = onnx.load(str(raw.path))
    simple, report = simplify_model(model)
    assert report.nodes_after < report.nodes_before
    assert report.constants_to_initializers > 0 and report.identities_removed > 0
    x = np.random.default_rng(0).random((1, 3, SIZE, SIZE), dtype=np.float32)
    run = [ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"]).run(None, {"images": x})[0]
           for m in (model, simple)]
    assert np.array_equal(run[0], run[1])
    assert raw.graph.problems() == []  # already deployable unsimplified; the simplifier only tidies


def _graph(nodes, inits, inputs, outputs):
    model = helper.make_model(helper.make_graph(nodes, "t", inputs, outputs, inits),
                              opset_imports=[helper.make_opsetid("", 17)])
    return onnx.shape_inference.infer_shapes(model)


def test_inspector_flags_scatternd_dynamic_resize_and_range():
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 8, 8])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, None)
    inits = [numpy_helper.from_array(np.array([0, 0, 0, 0], np.int64).reshape(1, 4), "idx"),
             numpy_helper.from_array(np.zeros(1, np.float32), "upd"),
             numpy_helper.from_array(np.array([1, 1, 2, 2], np.float32), "scales"),
             numpy_helper.from_array(np.array(0, np.int64), "zero"), numpy_helper.from_array(np.array(1, np.int64), "one"),
             numpy_helper.from_array(np.array([2], np.int64), "two")]
    nodes = [
        helper.make_node("ScatterND", ["x", "idx", "upd"], ["s"]),
        # a Resize whose sizes come from the *data* (ReduceMax of the input): dynamic
        helper.make_node("ReduceMax", ["x"], ["m"], keepdims=0),
        helper.make_node("Cast", ["m"], ["mi"], to=TensorProto.INT64),
        helper.make_node("Range", ["zero", "mi", "one"], ["r"]),
        helper.make_node("Shape", ["r"], ["rs"]),
        helper.make_node("Concat", ["two", "rs"], ["half"], axis=0),
        helper.make_node("Concat", ["half", "half"], ["sizes"], axis=0),
        helper.make_node("Resize", ["s", "", "", "sizes"], ["big"], mode="nearest"),
        # a Resize with constant scales: fine
        helper.make_node("Resize", ["big", "", "scales"], ["y"], mode="nearest"),
    ]
    report = inspect_graph(_graph(nodes, inits, [x], [y]))
    assert len(report.scatter_nd) == 1 and len(report.dynamic_range) == 1 and len(report.dynamic_resize) == 1
    assert len(report.problems()) == 3


def test_shape_of_a_static_tensor_counts_as_constant():
    """Resize sizes computed from ``x.shape`` of a static input are constant (foldable), not dynamic."""
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 8, 8])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, None)
    inits = [numpy_helper.from_array(np.array([1, 1, 2, 2], np.int64), "k")]
    nodes = [helper.make_node("Shape", ["x"], ["sh"]), helper.make_node("Mul", ["sh", "k"], ["sizes"]),
             helper.make_node("Resize", ["x", "", "", "sizes"], ["y"], mode="nearest")]
    model = _graph(nodes, inits, [x], [y])
    report = inspect_graph(model)
    assert report.dynamic_resize == () and len(report.unfolded_resize) == 1
    simple, _ = simplify_model(model)
    assert inspect_graph(simple).unfolded_resize == () and [n.op_type for n in simple.graph.node] == ["Resize"]


def test_dynamic_export_is_flagged_and_runs_at_another_size(v5_checkpoint, v5_dynamic_onnx):
    from cropline.detect.backends import load_backend_detector

    result = v5_dynamic_onnx
    report = result.graph
    assert not report.static_input and report.dynamic_range  # grids from the run-time shape
    assert any("static" in p for p in report.problems())
    assert result.metadata.dynamic
    size = SIZE + 32
    onnx_det = load_backend_detector(result.path, backend="onnxruntime-cpu", img_size=size, conf_threshold=0.1)
    torch_det = load_backend_detector(v5_checkpoint, backend="torch", img_size=size, conf_threshold=0.1)
    _, x = torch_det.preprocess(np.full((100, 130, 3), 90, np.uint8))
    a, b = onnx_det.infer(x), torch_det.infer(x)
    assert a.shape == b.shape == (1, 3 * (20 * 20 + 10 * 10 + 5 * 5), 6)
    diff = np.abs(a - b)[0]
    assert diff[:, :4].max() / size <= 1e-4 and diff[:, 4:].max() <= 1e-4


def test_efficient_nms_graph_wiring(v5_nms_onnx):
    result = v5_nms_onnx
    model = onnx.load(str(result.path))
    onnx.checker.check_model(model, full_check=True)
    (plugin,) = [n for n in model.graph.node if n.op_type == PLUGIN_OP]
    assert plugin.domain == PLUGIN_DOMAIN
    attrs = {a.name: helper.get_attribute_value(a) for a in plugin.attribute}
    assert attrs["max_output_boxes"] == 100 and attrs["box_coding"] == 1 and attrs["background_class"] == -1
    assert attrs["score_threshold"] == pytest.approx(0.3) and attrs["iou_threshold"] == pytest.approx(0.5)
    assert tuple(o.name for o in model.graph.output) == NMS_OUTPUTS
    shapes = [tuple(d.dim_value for d in o.type.tensor_type.shape.dim) for o in model.graph.output]
    assert shapes == [(1, 1), (1, 100, 4), (1, 100), (1, 100)]
    assert result.metadata.output == "efficient_nms" and result.metadata.nms["max_det"] == 100
    assert result.graph.plugins == (f"{PLUGIN_DOMAIN}::{PLUGIN_OP}",) and result.graph.problems() == []
    # scores fed to the plugin are objectness × class probability, from the decoded output
    (mul,) = [n for n in model.graph.node if n.name == "nms/scores"]
    assert mul.op_type == "Mul" and list(plugin.input) == ["nms/boxes", "nms/scores"]


def test_export_config_errors():
    with pytest.raises(ConfigError, match="too old"):
        OnnxExportConfig(opset=11)
    with pytest.raises(ConfigError, match="dynamo"):
        OnnxExportConfig(exporter="dynamo", opset=17)
    with pytest.raises(ConfigError, match="multiple of 32"):
        OnnxExportConfig(img_size=100)
