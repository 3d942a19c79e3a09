"""Shared models and exports for the export tests (small: 128 px inputs, built once per session).

An untrained YOLOv5 barely responds to its input (its activations shrink layer by layer, so every score sits at the
prior and NMS sees nothing), which would make "identical boxes after NMS" a test that cannot fail. The
*responsive* checkpoints here have their BatchNorm statistics measured on real-looking images (so every layer
passes a unit-scale signal) and a head that gives a few dozen to a few hundred boxes per image, with scores spread
over (0, 1) — a stand-in for a trained model whose shipped weights may not exist yet.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from cropline.detect.nms import letterbox, to_input_array
from cropline.export.checked import synthetic_check_images
from cropline.export.onnx_export import OnnxExportConfig, export_onnx
from cropline.models.checkpoint import ModelSpec, save_checkpoint
from cropline.models.yolo import build_model, model_config

SIZE = 128
SHARED_DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
#: Spread and centre of the head's logits over the images: many boxes with well-separated scores.
HEAD_LOGIT_STD, HEAD_BIAS = 1.5, -1.5


def responsive_checkpoint(name: str, path: Path, images: list[np.ndarray], size: int = SIZE) -> Path:
    """A checkpoint of ``name`` whose outputs depend on the image (see the module docstring).

    The backbone and neck keep their default initialisation (no cancellation between large terms, so float32
    rounding stays at the level of a trained network); each head conv is rescaled so that its logits have a
    standard deviation of ``HEAD_LOGIT_STD`` over the images' feature maps.
    """
    torch.manual_seed(0)
    model = build_model(name, img_size=size).eval()
    batch = torch.from_numpy(np.concatenate([to_input_array(letterbox(im, size).image) for im in images]))
    with torch.no_grad():
        features = model.features(batch)
        for conv, feature in zip(model.detect.m, features, strict=True):
            centred = feature - feature.mean(dim=(0, 2, 3), keepdim=True)
            nn.init.normal_(conv.weight)
            nn.init.zeros_(conv.bias)
            logits = nn.functional.conv2d(centred, conv.weight)
            conv.weight.mul_(HEAD_LOGIT_STD / logits.std())
            bias = HEAD_BIAS - nn.functional.conv2d(feature.mean(dim=(0, 2, 3), keepdim=True), conv.weight)
            conv.bias.copy_(bias.flatten())
    spec = ModelSpec(name, model_config(name), 1, size, ("maize",))
    return save_checkpoint(path, spec, model.state_dict())



@pytest.fixture(scope="session")
def drone_images() -> list[np.ndarray]:
    """Four synthetic drone images (576×768 BGR) of maize rows."""
    return synthetic_check_images(4)


@pytest.fixture(scope="session")
def real_images() -> list[np.ndarray]:
    """Two 408×500 crops of real maize_uav drone plots (two rows of seedlings each); skipped without ../shared/data."""
    import cv2

    folder = SHARED_DATA / "maize_uav" / "images"
    files = sorted(folder.glob("*.jpg"))[:2] if folder.is_dir() else []
    if not files:
        pytest.skip(f"real maize_uav images not found under {folder}")
    crops = []
    for f in files:
        image = cv2.imread(str(f))
        crops.append(image[:, 700:1200])
    return crops


@pytest.fixture(scope="session")
def export_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("export")


@pytest.fixture(scope="session")
def tia_checkpoint(export_dir, drone_images) -> Path:
    return responsive_checkpoint("tia-yolov5n", export_dir / "tia.pt", drone_images)


@pytest.fixture(scope="session")
def v5_checkpoint(export_dir, drone_images) -> Path:
    return responsive_checkpoint("yolov5n", export_dir / "v5.pt", drone_images)


@pytest.fixture(scope="session")
def tia_onnx(export_dir, tia_checkpoint):
    """The static FP32 TIA-YOLOv5n export (an :class:`~cropline.export.onnx_export.OnnxExport`)."""
    return export_onnx(tia_checkpoint, export_dir / "tia.onnx", OnnxExportConfig())


@pytest.fixture(scope="session")
def v5_onnx(export_dir, v5_checkpoint):
    return export_onnx(v5_checkpoint, export_dir / "v5.onnx", OnnxExportConfig())


@pytest.fixture(scope="session")
def v5_half_onnx(export_dir, v5_checkpoint):
    """YOLOv5n exported as an FP16 graph."""
    return export_onnx(v5_checkpoint, export_dir / "v5_16.onnx", OnnxExportConfig(half=True))


@pytest.fixture(scope="session")
def v5_dynamic_onnx(export_dir, v5_checkpoint):
    """YOLOv5n with symbolic batch/height/width."""
    return export_onnx(v5_checkpoint, export_dir / "v5_dyn.onnx", OnnxExportConfig(dynamic=True))


@pytest.fixture(scope="session")
def v5_nms_onnx(export_dir, v5_checkpoint):
    """YOLOv5n with TensorRT's EfficientNMS plugin in the graph (score 0.3, IoU 0.5, 100 boxes)."""
    from cropline.export.nms_plugin import EfficientNmsConfig

    cfg = EfficientNmsConfig(score_threshold=0.3, iou_threshold=0.5, max_det=100)
    return export_onnx(v5_checkpoint, export_dir / "v5_nms.onnx", OnnxExportConfig(nms=cfg))
