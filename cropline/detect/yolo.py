"""The trained YOLO detector: a :class:`~cropline.detect.base.Detector` over a cropline checkpoint.

    detector = YoloDetector.from_checkpoint("weights/tia-yolov5n-maize.pt")
    detections = detector(image_bgr)          # Detections in original image pixels

Pipeline: :func:`~cropline.detect.nms.letterbox` → torch model (CPU: float32 in ``channels_last``, which
measured about 1.5× faster on these CPUs) → :func:`~cropline.detect.nms.postprocess`. The ONNX/TensorRT backends
reuse the same two functions, so all backends give the same boxes for the same network output.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from cropline.detect.base import Detections
from cropline.detect.nms import NmsConfig, letterbox, postprocess, to_input_array
from cropline.models.checkpoint import ModelSpec, load_model
from cropline.models.yolo import YoloV5


class YoloDetector:
    """Run a YOLOv5/TIA-YOLOv5 model on BGR ``uint8 (H, W, 3)`` images.

    Args:
        model: the network (eval mode is set here).
        names: class names.
        img_size: square network input size in pixels (a multiple of 32).
        nms: thresholds (:class:`~cropline.detect.nms.NmsConfig`).
        device: ``"cpu"`` or a CUDA device.
    """

    def __init__(self, model: YoloV5, names: tuple[str, ...], img_size: int = 640, nms: NmsConfig | None = None,
                 device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        self.memory_format = torch.channels_last if self.device.type == "cpu" else torch.contiguous_format
        self.model = model.eval().to(self.device, memory_format=self.memory_format)
        self.names = tuple(names)
        self.img_size = int(img_size)
        self.nms = nms or NmsConfig()

    @classmethod
    def from_checkpoint(cls, path: str | Path, img_size: int | None = None, nms: NmsConfig | None = None,
                        device: str | torch.device = "cpu", **nms_overrides) -> YoloDetector:
        """Load ``path`` (a ``.pt`` from ``cropline train``); ``img_size`` defaults to the training size."""
        model, spec = load_model(path, img_size)
        nms = replace(nms or NmsConfig(), **nms_overrides)
        return cls(model, spec.names, img_size or spec.img_size, nms, device)

    def forward_input(self, input_nchw: np.ndarray) -> np.ndarray:
        """The raw decoded head output ``(B, N, 5 + nc)`` float32 for a ``(B, 3, S, S)`` float input in [0, 1]."""
        x = torch.from_numpy(input_nchw).to(self.device).contiguous(memory_format=self.memory_format)
        with torch.inference_mode():
            return self.model(x).float().cpu().numpy()

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8:
            raise ValueError(f"YoloDetector: expected a BGR uint8 (H, W, 3) image, got {image_bgr.dtype} "
                             f"{image_bgr.shape}")
        lb = letterbox(image_bgr, self.img_size)
        prediction = self.forward_input(to_input_array(lb.image))
        return postprocess(prediction[0], lb, self.nms, self.names)


def load_detector(path: str | Path, **kwargs) -> YoloDetector:
    """Shorthand for :meth:`YoloDetector.from_checkpoint` (what ``cropline offset --detector`` calls)."""
    return YoloDetector.from_checkpoint(path, **kwargs)


__all__ = ["ModelSpec", "YoloDetector", "load_detector"]
