"""Build a detector from a command-line spec: ``classical[:INDEX]`` or a weights file (``.pt``, ``.onnx``, ``.engine``)."""

from __future__ import annotations

from pathlib import Path

from cropline.detect.base import Detector
from cropline.errors import InputError

CLASSICAL_INDICES = ("exg", "exgr", "hsv")


def build_detector(spec: str, *, conf: float | None = None, img_size: int | None = None,
                   backend: str | None = None) -> Detector:
    """``"classical"`` (ExG + Otsu), ``"classical:exgr"``, or a path to trained weights.

    ``.pt`` runs through PyTorch; ``.onnx`` and ``.engine`` go through :mod:`cropline.export.backends`
    (ONNX Runtime, OpenCV DNN or TensorRT, chosen by ``backend``).
    """
    if spec == "classical" or spec.startswith("classical:"):
        from cropline.detect.classical import ClassicalDetector

        index = spec.split(":", 1)[1] if ":" in spec else "exg"
        if index not in CLASSICAL_INDICES:
            raise InputError(f"unknown vegetation index {index!r}; expected one of {', '.join(CLASSICAL_INDICES)}",
                             field="--detector")
        return ClassicalDetector(index=index)
    path = Path(spec)
    if not path.is_file():
        raise InputError("no such weights file (or use --detector classical)", path=path, field="--detector")
    overrides = {} if conf is None else {"conf_threshold": conf}
    if path.suffix == ".pt":
        from cropline.detect.yolo import YoloDetector

        return YoloDetector.from_checkpoint(path, img_size=img_size, **overrides)
    if path.suffix in (".onnx", ".engine"):
        try:
            from cropline.export.backends import load_backend_detector
        except ModuleNotFoundError:
            raise InputError("ONNX/TensorRT detectors need cropline.export, which this install lacks",
                             path=path) from None
        return load_backend_detector(path, backend=backend, img_size=img_size, **overrides)
    raise InputError(f"unknown weights format {path.suffix!r}; expected .pt, .onnx or .engine", path=path,
                     field="--detector")
