"""The PyTorch backend: a cropline checkpoint through :class:`~cropline.detect.yolo.YoloDetector`'s forward path."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class TorchBackend:
    """The PyTorch model of a checkpoint, through :class:`~cropline.detect.yolo.YoloDetector`'s forward path."""

    def __init__(self, weights: str | Path, img_size: int | None = None, *, device: str = "cpu",
                 threads: int | None = None, input_hw: tuple[int, int] | None = None) -> None:

        from cropline.detect.yolo import YoloDetector

        # square input (the exported graphs' shape), BatchNorm folded, threads: the given number or cropline's policy
        self.detector = YoloDetector.from_checkpoint(weights, img_size=img_size, device=device, rect=False,
                                                     threads=int(threads) if threads else "auto")
        size = self.detector.img_size
        # a rectangular input (the shape of a graph exported for one camera's frames) runs eagerly as well
        self.input_hw = tuple(input_hw) if input_hw is not None else (size, size)
        self.name = "torch" if device == "cpu" else f"torch-{device}"
        self.names = self.detector.names
        self.model_name = ""

    def run(self, input_nchw: np.ndarray) -> np.ndarray:
        return self.detector.forward_input(input_nchw)
