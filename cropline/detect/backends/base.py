"""The interface every inference backend implements (see :mod:`cropline.detect.backends`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

BACKENDS = ("torch", "onnxruntime", "onnxruntime-cpu", "onnxruntime-cuda", "onnxruntime-tensorrt", "opencv",
            "tensorrt")

@dataclass(frozen=True)
class NmsGraphOutput:
    """The four outputs of a graph with TensorRT's EfficientNMS plugin (see :mod:`cropline.export.nms_plugin`).

    Attributes:
        num_dets: valid rows in the arrays below.
        xyxy_input_px: ``(K, 4)`` float32 box corners in input pixels.
        score: ``(K,)`` float32.
        class_id: ``(K,)`` int32.
    """

    num_dets: int
    xyxy_input_px: np.ndarray
    score: np.ndarray
    class_id: np.ndarray


class InferenceBackend(Protocol):
    """One network runtime.

    Attributes:
        name: backend name (one of :data:`BACKENDS`, with the execution provider for ONNX Runtime).
        input_hw: the input size it accepts, ``(H, W)``.
    """

    name: str
    input_hw: tuple[int, int]

    def run(self, input_nchw: np.ndarray) -> np.ndarray | NmsGraphOutput:
        """``(1, 3, H, W)`` float32 in ``[0, 1]`` → ``(1, N, 5 + nc)`` float32 (or the NMS graph's outputs)."""
        ...
