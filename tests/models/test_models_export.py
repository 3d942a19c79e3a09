"""The models trace to an ONNX graph that TensorRT-bound exports need: one output, no ScatterND, no Im2Col."""

from __future__ import annotations

import io

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from cropline.models import build_model

SIZE = 64
#: Ops that the head and the involution must not produce (slice writes → ScatterND; nn.Unfold → Im2Col).
FORBIDDEN_OPS = {"ScatterND", "ScatterElements", "Im2Col", "Col2Im", "NonZero", "Loop"}


@pytest.mark.parametrize("name", ["yolov5n", "tia-yolov5n"])
def test_onnx_export_is_static_and_matches_torch(name):
    torch.manual_seed(0)
    model = build_model(name, num_classes=2, img_size=SIZE).eval()
    x = torch.rand(1, 3, SIZE, SIZE)
    buffer = io.BytesIO()
    torch.onnx.export(model, (x,), buffer, opset_version=17, dynamo=False, input_names=["images"],
                      output_names=["detections"])
    graph = onnx.load_from_string(buffer.getvalue())
    ops = {node.op_type for node in graph.graph.node}
    assert not ops & FORBIDDEN_OPS, ops & FORBIDDEN_OPS
    resize_modes = [a.s for n in graph.graph.node if n.op_type == "Resize" for a in n.attribute if a.name == "mode"]
    assert all(mode == b"nearest" for mode in resize_modes)
    (output,) = graph.graph.output
    dims = [d.dim_value for d in output.type.tensor_type.shape.dim]
    assert dims == [1, 3 * (8 * 8 + 4 * 4 + 2 * 2), 7]
    session = ort.InferenceSession(buffer.getvalue(), providers=["CPUExecutionProvider"])
    (onnx_out,) = session.run(None, {"images": x.numpy()})
    with torch.no_grad():
        torch_out = model(x).numpy()
    assert np.allclose(onnx_out, torch_out, atol=1e-3, rtol=1e-4)
