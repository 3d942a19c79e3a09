"""The OpenCV DNN backend: an ONNX file in ``cv2.dnn`` (CPU, or the CUDA target when OpenCV was built with it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cropline.errors import InputError


class OpenCvBackend:
    """An ONNX file in OpenCV's DNN module (the CPU path unless ``target="cuda"`` and OpenCV has CUDA)."""

    def __init__(self, path: str | Path, *, threads: int | None = None, target: str = "cpu") -> None:
        import cv2

        path = Path(path)
        if threads:
            cv2.setNumThreads(int(threads))
        try:
            self.net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as exc:
            lines = [ln for ln in str(exc).splitlines() if ln.strip()]
            raise InputError(f"OpenCV DNN cannot load this graph: {lines[-1].strip()[:300] if lines else exc}",
                             path=path, hint="OpenCV DNN needs a static (non --dynamic) graph") from None
        if target == "cuda":
            self.net.setPreferableBackend(cv2.dnn.DNN_BACKEND_CUDA)
            self.net.setPreferableTarget(cv2.dnn.DNN_TARGET_CUDA)
        else:
            self.net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
            self.net.setPreferableTarget(cv2.dnn.DNN_TARGET_CPU)
        self.name = f"opencv-{target}"
        self.input_hw = (0, 0)  # set by the loader from the metadata
        self.output_names = self.net.getUnconnectedOutLayersNames()

    def run(self, input_nchw: np.ndarray) -> np.ndarray:
        self.net.setInput(np.ascontiguousarray(input_nchw, dtype=np.float32))
        out = self.net.forward(self.output_names[0]) if len(self.output_names) == 1 else self.net.forward()
        return np.asarray(out, dtype=np.float32)
