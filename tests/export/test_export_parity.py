"""ONNX Runtime and OpenCV DNN against PyTorch: raw outputs within 1e-4 and identical boxes after the shared NMS.

Run on the exported TIA-YOLOv5n and YOLOv5n (responsive checkpoints, see conftest), on real maize_uav drone crops
when ``../shared/data`` is present and on synthetic drone images always. Boxes are in input pixels (up to about
1,200 px here), where float32 itself rounds at ~1e-4 px, so the 1e-4 bound is applied to scores and to boxes as
a fraction of the input size; the pixel difference is bounded separately.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cropline.detect.backends import load_backend_detector
from cropline.detect.base import Detections
from cropline.export.parity import compare_detectors, match_boxes

CONF = 0.1  # low, so that each image gives many boxes and the comparison has something to compare
#: Minimum boxes over the images for the box comparison to count (a comparison of two empty sets proves nothing).
MIN_BOXES = 50


def _check(checkpoint, onnx_path, images, backend):
    reference = load_backend_detector(checkpoint, backend="torch", conf_threshold=CONF)
    candidate = load_backend_detector(onnx_path, backend=backend, conf_threshold=CONF)
    report = compare_detectors(reference, candidate, images)
    assert report.images == len(images)
    assert report.max_abs_diff_scores <= 1e-4, report.summary()
    assert report.max_abs_diff_boxes_rel <= 1e-4, report.summary()
    assert report.max_abs_diff_boxes_px <= 0.05, report.summary()
    assert report.boxes_reference >= MIN_BOXES, report.summary()
    assert report.identical_boxes and report.boxes_matched == report.boxes_reference == report.boxes_candidate
    assert report.max_corner_diff_px < 0.05 and report.max_score_diff <= 1e-4
    return report


@pytest.mark.parametrize("backend", ["onnxruntime-cpu", "opencv"])
def test_tia_matches_torch_on_real_images(tia_checkpoint, tia_onnx, real_images, backend):
    _check(tia_checkpoint, tia_onnx.path, real_images, backend)


@pytest.mark.parametrize("backend", ["onnxruntime-cpu", "opencv"])
def test_tia_matches_torch_on_synthetic_images(tia_checkpoint, tia_onnx, drone_images, backend):
    _check(tia_checkpoint, tia_onnx.path, drone_images[:2], backend)


def test_yolov5n_matches_torch(v5_checkpoint, v5_onnx, drone_images):
    _check(v5_checkpoint, v5_onnx.path, drone_images[:2], "onnxruntime-cpu")


def test_fp16_graph_and_the_check_never_calls_it_exact(v5_checkpoint, v5_half_onnx, drone_images):
    """An FP16 graph is FP16 end to end and runs; the check reports how far it is from FP32, NaN included.

    The stand-in checkpoint's head has very large weights on very small features (see conftest), which overflow
    float16 — the failure mode behind "FP16 ONNX gives no detections" on Jetsons. The report must say so rather
    than let NaN slip through ``max()`` as a zero difference.
    """
    import onnx

    half = v5_half_onnx
    assert half.metadata.precision == "fp16" and half.graph.inputs[0].dtype == "float16"
    assert half.graph.outputs[0].dtype == "float16" and half.graph.problems() == []
    weights = [i for i in onnx.load(str(half.path)).graph.initializer
               if i.data_type in (1, 10) and np.prod(i.dims) > 4]  # Resize scales stay float32 by the ONNX spec
    assert weights and all(i.data_type == 10 for i in weights)  # every float weight is float16
    reference = load_backend_detector(v5_checkpoint, backend="torch", conf_threshold=CONF)
    candidate = load_backend_detector(half.path, backend="onnxruntime-cpu", conf_threshold=CONF)
    report = compare_detectors(reference, candidate, drone_images[:1])
    assert not report.identical_boxes
    assert report.nonfinite > 0 or report.max_abs_diff_scores > 1e-4
    if report.nonfinite:
        assert report.max_abs_diff == float("inf") and "NaN/inf" in report.summary()


def test_box_matching_known_answers():
    a = Detections(np.array([[0, 0, 10, 10], [20, 20, 30, 30], [0, 0, 10, 10.0]]), np.array([0.9, 0.8, 0.7]),
                   np.array([0, 0, 1]))
    same = match_boxes(a, a)
    assert same.identical and same.matched == 3 and same.max_corner_diff_px == 0
    shifted = Detections(a.xyxy_px + [0.001, 0, 0.001, 0], a.confidence, a.class_id)
    assert match_boxes(a, shifted).identical  # IoU 0.9999 >= 0.999
    moved = Detections(a.xyxy_px + [1, 0, 1, 0], a.confidence, a.class_id)  # IoU 0.82
    assert match_boxes(a, moved).matched == 0 and not match_boxes(a, moved).identical
    relabelled = Detections(a.xyxy_px, a.confidence, np.array([0, 0, 0]))  # same boxes, one class differs
    assert match_boxes(a, relabelled).matched == 2
    assert not match_boxes(a, a[[0, 1]]).identical  # a box left over


def test_nms_near_tie_swap_is_named_not_hidden():
    """Two overlapping boxes with scores 1e-7 apart: each backend's NMS kept a different one."""
    keep_a = Detections(np.array([[0, 0, 10, 10.0], [50, 50, 60, 60]]), np.array([0.2554726, 0.9]), np.array([0, 0]))
    keep_b = Detections(np.array([[4, 0, 14, 10.0], [50, 50, 60, 60]]), np.array([0.2554725, 0.9]), np.array([0, 0]))
    agree = match_boxes(keep_a, keep_b)
    assert not agree.identical and agree.matched == 1 and agree.tie_flips == 1 and agree.identical_up_to_ties
    far_apart = Detections(keep_b.xyxy_px, np.array([0.2454725, 0.9]), keep_b.class_id)  # 0.01 lower: a real change
    other = match_boxes(keep_a, far_apart)
    assert other.tie_flips == 0 and not other.identical_up_to_ties


SHIPPED = Path(__file__).resolve().parents[2] / "weights"


@pytest.mark.parametrize("name", ["tia-yolov5n", "yolov5n"])
def test_shipped_model_matches_torch_on_real_images(name, real_images, tmp_path):
    """The trained weights in weights/: the exported graph scores and boxes like PyTorch on real drone crops."""
    from cropline.export.onnx_export import export_onnx

    weights = SHIPPED / f"{name}-maize.pt"
    if not weights.is_file():
        pytest.skip(f"no shipped weights at {weights}")
    exported = export_onnx(weights, tmp_path / f"{name}.onnx")
    assert exported.graph.problems() == [] and exported.graph.scatter_nd == ()
    reference = load_backend_detector(weights, backend="torch", conf_threshold=CONF)
    for backend in ("onnxruntime-cpu", "opencv"):
        candidate = load_backend_detector(exported.path, backend=backend, conf_threshold=CONF)
        report = compare_detectors(reference, candidate, real_images)
        assert report.max_abs_diff_scores <= 1e-4 and report.max_abs_diff_boxes_rel <= 1e-4, report.summary()
        assert report.boxes_reference >= 20 and report.identical_up_to_ties, report.summary()


def test_rectangular_export_for_a_camera_gives_the_eager_rect_path_boxes(v5_checkpoint, drone_images, tmp_path):
    """``frame_hw``: the graph is exported at the shape the rectangular letterbox makes of the camera's frames
    (wide frames at 128 → 128×64 instead of 128×128), and on those frames ONNX Runtime gives the boxes of the eager
    torch detector with its own rectangular letterbox."""
    import cv2

    from cropline.detect.yolo import YoloDetector
    from cropline.export.onnx_export import OnnxExportConfig, export_onnx

    frames = [cv2.resize(im, (856, 480)) for im in drone_images[:2]]
    rect = export_onnx(v5_checkpoint, tmp_path / "rect.onnx", OnnxExportConfig(frame_hw=(480, 856)))
    assert rect.metadata.input_hw == (96, 128)  # 480·128/856 = 71.8 → 72, padded to 96
    candidate = load_backend_detector(rect.path, backend="onnxruntime-cpu", conf_threshold=CONF)
    eager = YoloDetector.from_checkpoint(v5_checkpoint, rect=True)
    eager.nms = candidate.nms
    n = 0
    for im in frames:
        a, b = eager(im), candidate(im)
        n += len(a)
        agreement = match_boxes(a, b)
        assert agreement.identical, agreement
    assert n >= 20
    # the graph is static: asking for another size is refused with the re-export hint
    with pytest.raises(Exception, match="static at 128x96"):
        load_backend_detector(rect.path, backend="onnxruntime-cpu", img_size=256)
