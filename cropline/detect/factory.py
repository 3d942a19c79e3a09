"""Build a detector from a command-line spec: ``classical[:INDEX]``, a weights file (``.pt``, ``.onnx``, ``.engine``)
or the name of shipped weights (``yolov5n-maize`` → ``weights/yolov5n-maize.pt``, see :mod:`cropline.resources`),
or a role (``forward`` → the cab-camera model, ``drone`` → the maize_uav model; :data:`ALIASES`)."""

from __future__ import annotations

from pathlib import Path

from cropline.detect.base import Detector
from cropline.errors import InputError
from cropline.resources import WEIGHT_ROLES, find_shipped, list_shipped

CLASSICAL_INDICES = ("exg", "exgr", "hsv")
#: Role names for shipped weights (:data:`cropline.resources.WEIGHT_ROLES`): ``--detector forward`` is the
#: cab-camera model, ``drone`` the maize_uav model.
ALIASES = WEIGHT_ROLES


def build_detector(spec: str, *, conf: float | None = None, img_size: int | None = None,
                   backend: str | None = None, work_scale: float = 1.0) -> Detector:
    """``"classical"`` (ExG + Otsu), ``"classical:exgr"``, a path to trained weights, or shipped weights by name.

    A path that exists wins over a shipped file of the same name. ``.pt`` runs through PyTorch; ``.onnx`` and
    ``.engine`` go through :mod:`cropline.detect.backends` (ONNX Runtime, OpenCV DNN or TensorRT, chosen by
    ``backend``). ``work_scale`` (classical only): the working resolution, see
    :class:`~cropline.detect.classical.ClassicalDetector`; a network's is its input size (``img_size``).
    """
    if spec == "classical" or spec.startswith("classical:"):
        from cropline.detect.classical import ClassicalDetector

        index = spec.split(":", 1)[1] if ":" in spec else "exg"
        if index not in CLASSICAL_INDICES:
            raise InputError(f"unknown vegetation index {index!r}; expected one of {', '.join(CLASSICAL_INDICES)}",
                             field="--detector")
        return ClassicalDetector(index=index, work_scale=work_scale)
    if work_scale != 1.0:
        raise InputError("--work-scale applies to the classical detector; a network's working resolution is its "
                         "input size", field="--work-scale", hint="use --img for a YOLO detector")
    path = find_shipped("weights", spec)  # a role name (forward, drone) included
    if path is None and spec in ALIASES:
        raise InputError(f"--detector {spec} means the shipped weights {ALIASES[spec]}.pt, which this "
                         "installation lacks (weights ship in the repository checkout, not the wheel)",
                         field="--detector", hint="pass a weights file, or --detector classical")
    if path is None:
        shipped = ", ".join(list_shipped("weights"))
        raise InputError("no such weights file (or use --detector classical)", path=Path(spec), field="--detector",
                         hint=f"shipped weights: {shipped}" if shipped else None)
    overrides = {} if conf is None else {"conf_threshold": conf}
    if path.suffix == ".pt":
        from cropline.detect.yolo import YoloDetector

        return YoloDetector.from_checkpoint(path, img_size=img_size, **overrides)
    if path.suffix in (".onnx", ".engine"):
        from cropline.detect.backends import load_backend_detector

        return load_backend_detector(path, backend=backend, img_size=img_size, **overrides)
    raise InputError(f"unknown weights format {path.suffix!r}; expected .pt, .onnx or .engine", path=path,
                     field="--detector")
