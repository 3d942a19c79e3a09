"""Backends behind one interface: the detector factory, shared pre/post-processing, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from cropline.detect.backends import BackendDetector, load_backend_detector, onnx_metadata
from cropline.detect.backends.onnxruntime_backend import OnnxRuntimeBackend
from cropline.detect.base import Detector
from cropline.detect.factory import build_detector
from cropline.detect.nms import NmsConfig, letterbox, postprocess, to_input_array
from cropline.errors import InputError


def test_factory_builds_an_onnx_detector_with_the_shared_steps(tia_onnx, drone_images):
    detector = build_detector(str(tia_onnx.path), conf=0.2)
    assert isinstance(detector, BackendDetector) and isinstance(detector, Detector)
    assert detector.names == ("maize",) and detector.nms.conf_threshold == 0.2
    image = drone_images[0]
    dets = detector(image)
    # exactly letterbox → to_input_array → backend → postprocess, with the metadata's input size
    lb = letterbox(image, tia_onnx.metadata.input_hw)
    raw = detector.backend.run(to_input_array(lb.image)).copy()
    again = postprocess(raw[0], lb, NmsConfig(conf_threshold=0.2), ("maize",))
    assert len(dets) > 0 and np.array_equal(dets.xyxy_px, again.xyxy_px)
    h, w = image.shape[:2]
    assert dets.xyxy_px[:, [0, 2]].max() <= w and dets.xyxy_px[:, [1, 3]].max() <= h  # original pixels


def test_ort_output_buffer_is_reused_and_thread_count_applies(tia_onnx):
    backend = OnnxRuntimeBackend(tia_onnx.path, threads=1)
    assert backend.static and backend.providers[0] == "CPUExecutionProvider"
    assert backend.session.get_session_options().intra_op_num_threads == 1
    x = np.zeros((1, 3, 128, 128), np.float32)
    first = backend.run(x)
    second = backend.run(x + 0.5)
    assert first is second  # zero-copy: the bound output buffer, overwritten by the next call


def test_static_graph_refuses_another_size(tia_onnx):
    with pytest.raises(InputError, match="static at 128x128"):
        load_backend_detector(tia_onnx.path, img_size=256)


def test_missing_gpu_provider_says_how_to_get_it(tia_onnx):
    import onnxruntime as ort

    if "CUDAExecutionProvider" in ort.get_available_providers():
        pytest.skip("this onnxruntime has CUDA")
    from cropline.errors import DependencyError

    with pytest.raises(DependencyError, match="onnxruntime-gpu"):
        load_backend_detector(tia_onnx.path, backend="onnxruntime-cuda")


def test_nms_graph_is_refused_by_onnx_backends_with_a_hint(v5_nms_onnx):
    path = v5_nms_onnx.path
    with pytest.raises(InputError, match="EfficientNMS") as info:
        load_backend_detector(path, backend="onnxruntime")
    assert "tensorrt" in str(info.value)


def test_opencv_states_why_it_cannot_load_a_dynamic_graph(v5_dynamic_onnx):
    import cv2

    path = v5_dynamic_onnx.path
    if int(cv2.__version__.split(".")[0]) >= 5:  # OpenCV 5's new DNN engine runs symbolic shapes
        image = np.random.default_rng(3).integers(0, 255, (128, 128, 3), dtype=np.uint8)
        cv_det = load_backend_detector(path, backend="opencv", img_size=128)
        ort_det = load_backend_detector(path, backend="onnxruntime", img_size=128)
        lb, x = cv_det.preprocess(image)
        assert np.allclose(cv_det.infer(x), ort_det.infer(x), rtol=1e-4, atol=1e-3)
        return
    with pytest.raises(InputError, match="OpenCV DNN cannot load this graph") as info:
        load_backend_detector(path, backend="opencv", img_size=128)
    assert "static" in str(info.value)


def test_foreign_yolo_onnx_without_metadata_loads_with_defaults(tia_onnx, tmp_path):
    import onnx

    model = onnx.load(str(tia_onnx.path))
    del model.metadata_props[:]
    path = tmp_path / "foreign.onnx"
    onnx.save(model, str(path))
    meta = onnx_metadata(path)
    assert meta.input_hw == (128, 128) and meta.names == ("class0",) and meta.model == "unknown"
    assert len(load_backend_detector(path)(np.full((64, 64, 3), 100, np.uint8)).names) == 1


def test_unknown_backend_and_wrong_file_type(tia_onnx, tia_checkpoint):
    with pytest.raises(InputError, match="unknown backend"):
        load_backend_detector(tia_onnx.path, backend="tflite")
    with pytest.raises(InputError, match="torch backend runs checkpoints"):
        load_backend_detector(tia_onnx.path, backend="torch")
    with pytest.raises(InputError, match="runs .onnx files"):
        load_backend_detector(tia_checkpoint, backend="opencv")
    with pytest.raises(InputError, match="runs .engine files"):
        load_backend_detector(tia_onnx.path, backend="tensorrt")
