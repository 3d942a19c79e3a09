"""YoloDetector: the Detector protocol over a checkpoint, boxes in original pixels, batch-free numpy path."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cropline.detect.base import Detector
from cropline.detect.nms import letterbox, postprocess, to_input_array
from cropline.detect.yolo import YoloDetector, load_detector
from cropline.errors import ConfigError, InputError
from cropline.models import build_model
from cropline.models.checkpoint import ModelSpec, save_checkpoint


@pytest.fixture
def checkpoint(tmp_path):
    torch.manual_seed(0)
    model = build_model("yolov5n", num_classes=2, img_size=64)
    spec = ModelSpec("yolov5n", model.config, 2, 64, ("maize", "weed"))
    return save_checkpoint(tmp_path / "m.pt", spec, model.state_dict(), half=True), model


def test_detector_protocol_and_original_pixel_frame(checkpoint):
    path, model = checkpoint
    detector = load_detector(path, conf_threshold=0.0, max_det=50)
    assert isinstance(detector, Detector) and detector.names == ("maize", "weed")
    image = np.random.default_rng(0).integers(0, 255, (40, 128, 3), dtype=np.uint8)
    det = detector(image)
    assert 0 < len(det) <= 50
    assert np.all(det.xyxy_px >= 0) and np.all(det.xyxy_px[:, [0, 2]] <= 128) and np.all(det.xyxy_px[:, [1, 3]] <= 40)
    # The same numbers through the plain numpy path that the ONNX/TensorRT backends use (fp16 weights
    # reloaded as float32, so compare against the checkpoint's own model).
    lb = letterbox(image, 64, stride=32)  # the torch path's rectangular letterbox: 64 x 20 → 64 x 32
    assert lb.image.shape == (32, 64, 3)
    with torch.no_grad():
        raw = detector.model(torch.from_numpy(to_input_array(lb.image))).numpy()
    again = postprocess(raw, lb, detector.nms, detector.names)
    assert np.allclose(again.xyxy_px, det.xyxy_px) and np.array_equal(again.class_id, det.class_id)


def test_folded_batchnorm_and_channels_last_give_the_same_boxes(checkpoint):
    """BN folding and memory format change float rounding only; the square path is the old path."""
    from cropline.models.fuse import count_batchnorms

    path, _ = checkpoint
    image = np.random.default_rng(1).integers(0, 255, (48, 96, 3), dtype=np.uint8)
    plain = YoloDetector.from_checkpoint(path, conf_threshold=0.0, fuse=False, channels_last=False, rect=False)
    fast = YoloDetector.from_checkpoint(path, conf_threshold=0.0, rect=False)
    assert count_batchnorms(plain.model) > 0 and count_batchnorms(fast.model) == 0
    lb, x = plain.preprocess(image)
    a, b = plain.forward_input(x.copy()), fast.forward_input(x.copy())
    assert np.allclose(a, b, rtol=1e-4, atol=1e-3)
    da, db = plain(image), fast(image)
    assert 0 < len(da) == len(db) and np.abs(da.xyxy_px - db.xyxy_px).max() < 1e-3


def test_frozen_graph_per_shape_gives_the_eager_outputs(checkpoint, monkeypatch):
    """``jit``: a shape seen ``JIT_AFTER_CALLS`` times runs a frozen TorchScript graph with the eager outputs (to
    float rounding); another shape starts eager; at most ``JIT_SHAPES`` graphs are kept; a torch whose tracing
    fails stays eager."""
    from cropline.detect import yolo

    path, _ = checkpoint
    eager = YoloDetector.from_checkpoint(path, jit=False, threads=None)
    frozen = YoloDetector.from_checkpoint(path, threads=None)
    assert frozen.jit  # the default on CPU
    rng = np.random.default_rng(0)
    x = to_input_array(letterbox(rng.integers(0, 255, (40, 128, 3), dtype=np.uint8), 64, stride=32).image)
    for call in range(yolo.JIT_AFTER_CALLS + 1):
        np.testing.assert_allclose(frozen.forward_input(x), eager.forward_input(x), rtol=1e-4, atol=1e-4)
        graph = frozen._graphs[tuple(x.shape)]
        assert isinstance(graph, int) == (call < yolo.JIT_AFTER_CALLS - 1), call
    for k in range(yolo.JIT_SHAPES + 1):  # more shapes than are kept: the oldest graph goes
        y = np.zeros((1, 3, 32, 64 + 32 * (k + 1)), np.float32)
        for _ in range(yolo.JIT_AFTER_CALLS):
            frozen.forward_input(y)
    assert sum(not isinstance(v, int) for v in frozen._graphs.values()) == yolo.JIT_SHAPES
    assert tuple(x.shape) not in frozen._graphs or isinstance(frozen._graphs[tuple(x.shape)], int)

    def broken(*args, **kwargs):
        raise RuntimeError("no TorchScript here")

    monkeypatch.setattr(torch.jit, "trace", broken)
    fallback = YoloDetector.from_checkpoint(path, threads=None)
    for _ in range(yolo.JIT_AFTER_CALLS + 1):
        np.testing.assert_allclose(fallback.forward_input(x), eager.forward_input(x), rtol=1e-5, atol=1e-5)
    assert not fallback.jit


def test_a_fused_graph_that_fails_or_disagrees_gives_way_to_the_plain_frozen_one(checkpoint, monkeypatch):
    """oneDNN fusion is tried first and checked against the eager output; where it raises, the plain frozen graph
    is used (jit stays on); where no frozen graph matches the eager output, the detector stays eager. The global
    fusion flag is restored either way."""
    from cropline.detect import yolo

    path, _ = checkpoint
    eager = YoloDetector.from_checkpoint(path, jit=False, threads=None)
    x = to_input_array(letterbox(np.random.default_rng(1).integers(0, 255, (40, 128, 3), dtype=np.uint8), 64,
                                 stride=32).image)
    real = torch.jit.enable_onednn_fusion
    asked = []

    def no_fusion(on: bool) -> None:
        asked.append(on)
        if on:
            raise RuntimeError("no oneDNN Graph on this CPU")
        real(on)

    monkeypatch.setattr(torch.jit, "enable_onednn_fusion", no_fusion)
    plain = YoloDetector.from_checkpoint(path, threads=None)
    for _ in range(yolo.JIT_AFTER_CALLS + 1):
        np.testing.assert_allclose(plain.forward_input(x), eager.forward_input(x), rtol=1e-4, atol=1e-4)
    assert True in asked and plain.jit and not isinstance(plain._graphs[tuple(x.shape)], int)
    assert not torch.jit.onednn_fusion_enabled()

    def missing() -> bool:  # a torch without the flag at all
        raise AttributeError("module 'torch.jit' has no attribute 'onednn_fusion_enabled'")

    monkeypatch.setattr(torch.jit, "onednn_fusion_enabled", missing)
    bare = YoloDetector.from_checkpoint(path, threads=None)
    for _ in range(yolo.JIT_AFTER_CALLS + 1):
        np.testing.assert_allclose(bare.forward_input(x), eager.forward_input(x), rtol=1e-4, atol=1e-4)
    assert bare.jit and not isinstance(bare._graphs[tuple(x.shape)], int)
    monkeypatch.setattr(yolo, "JIT_MATCH_ATOL_PX", -1.0)  # nothing can match: stay eager
    strict = YoloDetector.from_checkpoint(path, threads=None)
    for _ in range(yolo.JIT_AFTER_CALLS + 1):
        np.testing.assert_allclose(strict.forward_input(x), eager.forward_input(x), rtol=1e-6, atol=1e-6)
    assert not strict.jit


def test_wrapping_a_model_does_not_fold_the_callers_copy(checkpoint):
    from cropline.models.fuse import count_batchnorms

    _, model = checkpoint
    before = count_batchnorms(model)
    detector = YoloDetector(model, ("maize", "weed"), 64)
    assert count_batchnorms(model) == before and count_batchnorms(detector.model) == 0


def test_bad_checkpoints_fail_with_a_message(tmp_path):
    with pytest.raises(InputError, match="not found"):
        YoloDetector.from_checkpoint(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a readable checkpoint"):
        YoloDetector.from_checkpoint(junk)
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(ConfigError, match="not a cropline checkpoint"):
        YoloDetector.from_checkpoint(tmp_path / "other.pt")


def test_rejects_non_bgr_input(checkpoint):
    detector = YoloDetector.from_checkpoint(checkpoint[0])
    with pytest.raises(ValueError, match="BGR uint8"):
        detector(np.zeros((10, 10), np.uint8))
