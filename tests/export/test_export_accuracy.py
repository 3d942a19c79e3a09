"""mAP of an exported model through the trainer's evaluator: ONNX Runtime must score exactly what PyTorch scores."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from cropline.datasets.layout import write_dataset_yaml
from cropline.export.accuracy import backend_metrics
from cropline.synth.drone import DroneSpec, image_rng, render_drone_image


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    """Three synthetic drone images with their exact maize boxes, as a YOLO dataset (val split)."""
    root = tmp_path_factory.mktemp("ds")
    (root / "images" / "val").mkdir(parents=True)
    (root / "labels" / "val").mkdir(parents=True)
    spec = DroneSpec(width_px=256, height_px=192)
    for i in range(3):
        drone = render_drone_image(spec, image_rng(7, i))
        cv2.imwrite(str(root / "images" / "val" / f"{i}.png"), drone.image_bgr)
        xyxy = drone.boxes.xyxy_px
        w, h = drone.boxes.image_wh_px
        lines = [f"0 {(a + c) / 2 / w:.6f} {(b + d) / 2 / h:.6f} {(c - a) / w:.6f} {(d - b) / h:.6f}"
                 for a, b, c, d in xyxy]
        (root / "labels" / "val" / f"{i}.txt").write_text("\n".join(lines) + "\n")
    write_dataset_yaml(root / "data.yaml", names=["maize"], splits={"train": "images/val", "val": "images/val"})
    return root / "data.yaml"


def test_onnx_runtime_scores_what_torch_scores(tia_checkpoint, tia_onnx, tiny_dataset):
    torch_result = backend_metrics(tia_checkpoint, tiny_dataset, backend="torch", img_size=128)
    ort_result = backend_metrics(tia_onnx.path, tiny_dataset, backend="onnxruntime-cpu")
    t, o = torch_result.detection, ort_result.detection
    assert t.num_images == o.num_images == 3 and int(t.num_targets.sum()) > 20
    assert np.isfinite(t.map50) and t.map50 == pytest.approx(o.map50, abs=1e-9)
    assert t.map50_95 == pytest.approx(o.map50_95, abs=1e-9)
    assert t.precision == pytest.approx(o.precision, abs=1e-9) and t.recall == pytest.approx(o.recall, abs=1e-9)


def test_nms_graph_has_no_map(v5_nms_onnx, tiny_dataset):
    from cropline.errors import CroplineError

    with pytest.raises(CroplineError):  # ONNX Runtime cannot run it; TensorRT would, but mAP needs host NMS
        backend_metrics(v5_nms_onnx.path, tiny_dataset, backend="onnxruntime-cpu")
