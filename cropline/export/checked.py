"""``cropline export`` as one library call: export, then check the result against PyTorch on images.

    summary = export_model("weights/tia-yolov5n-maize.pt", ExportRequest(format="onnx"),
                           check_images=["datasets/maize_uav/data.yaml"])

The check runs the exported file and the checkpoint on the same letterboxed images
(:mod:`cropline.export.parity`): ONNX Runtime (CPU) and OpenCV DNN against PyTorch for an ONNX, TensorRT against
ONNX Runtime for an engine. Check images come from ``check_images`` (image files, folders, or a dataset YAML,
whose ``val`` split is used); without any, synthetic drone images (:mod:`cropline.synth.drone`, the training
domain) are rendered, and the summary says so.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from cropline.errors import CroplineError, InputError
from cropline.export.onnx_export import OnnxExport, OnnxExportConfig, export_onnx
from cropline.export.parity import ParityReport, compare_detectors
from cropline.export.tensorrt import EngineBuild, EngineBuildConfig

#: Images compared by default (each costs one PyTorch and one run per backend).
DEFAULT_CHECK_IMAGES = 8
#: Size of the synthetic check images when no real ones are given (px).
SYNTHETIC_CHECK_HW = (576, 768)
#: Low score threshold for the check: many boxes per image make the box comparison meaningful.
CHECK_CONF_THRESHOLD = 0.1


@dataclass(frozen=True)
class ExportRequest:
    """What to make. ``format="engine"`` exports an FP32 ONNX first when given a checkpoint, then builds on it."""

    format: Literal["onnx", "engine"] = "onnx"
    onnx: OnnxExportConfig = field(default_factory=OnnxExportConfig)
    engine: EngineBuildConfig = field(default_factory=EngineBuildConfig)


@dataclass(frozen=True)
class ExportSummary:
    """What :func:`export_model` did.

    Attributes:
        path: the file made (ONNX or engine).
        onnx: the ONNX export (``None`` when an existing ONNX was turned into an engine).
        engine: the engine build (``None`` for ONNX).
        checks: one :class:`~cropline.export.parity.ParityReport` per backend compared.
        skipped: ``backend: reason`` for each check that could not run.
        check_source: where the check images came from.
        accuracy: backend name → ``{"map50", "map50_95", "precision", "recall"}`` on the ``map_data`` split
            (empty unless asked for).
    """

    path: Path
    onnx: OnnxExport | None
    engine: EngineBuild | None
    checks: tuple[ParityReport, ...]
    skipped: tuple[str, ...]
    check_source: str
    accuracy: dict[str, dict[str, float]] = field(default_factory=dict)


def resolve_check_images(specs: Sequence[str | Path], limit: int = DEFAULT_CHECK_IMAGES) -> list[Path]:
    """Image files, folders of images, or dataset YAMLs (their ``val`` split) → at most ``limit`` image paths."""
    from cropline.datasets.images import is_image, list_images

    out: list[Path] = []
    for spec in specs:
        path = Path(spec)
        if path.is_dir():
            out += list_images(path)
        elif path.suffix.lower() in (".yaml", ".yml"):
            from cropline.datasets.layout import load_dataset_yaml

            out += list(load_dataset_yaml(path).images("val"))
        elif path.is_file() and is_image(path):
            out.append(path)
        else:
            raise InputError("not an image, an image folder or a dataset YAML", path=path, field="--check-images")
    if specs and not out:
        raise InputError("no images found for the check", field="--check-images")
    return out[:limit]


def synthetic_check_images(n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` synthetic drone images of maize rows (BGR uint8), deterministic for ``seed``."""
    from cropline.synth.drone import DroneSpec, image_rng, render_drone_image

    spec = DroneSpec(width_px=SYNTHETIC_CHECK_HW[1], height_px=SYNTHETIC_CHECK_HW[0])
    return [render_drone_image(spec, image_rng(seed, i)).image_bgr for i in range(n)]


def _load(paths: Sequence[Path]) -> list[np.ndarray]:
    from cropline.datasets.images import read_image_bgr

    return [read_image_bgr(p) for p in paths]


def _parity_checks(weights: Path | None, onnx_path: Path, images: list[np.ndarray], input_hw: tuple[int, int] | None,
                   engine_path: Path | None) -> tuple[list[ParityReport], list[str]]:
    """ONNX Runtime and OpenCV DNN against PyTorch (given the checkpoint); TensorRT against ONNX Runtime."""
    from cropline.detect.backends import load_backend_detector

    checks, skipped = [], []
    kw = {"conf_threshold": CHECK_CONF_THRESHOLD}
    ort_detector = None
    try:
        ort_detector = load_backend_detector(onnx_path, backend="onnxruntime-cpu", **kw)
    except CroplineError as exc:
        skipped.append(f"onnxruntime-cpu: {exc.detail}")
    if weights is not None:
        torch_detector = load_backend_detector(weights, backend="torch", img_size=max(input_hw) if input_hw else None,
                                               input_hw=input_hw, **kw)
        if ort_detector is not None:
            checks.append(compare_detectors(torch_detector, ort_detector, images))
        try:
            checks.append(compare_detectors(torch_detector, load_backend_detector(onnx_path, backend="opencv", **kw),
                                            images))
        except CroplineError as exc:
            skipped.append(f"opencv: {exc.detail}")
    if engine_path is not None and ort_detector is not None:
        try:
            trt_detector = load_backend_detector(engine_path, backend="tensorrt", **kw)
            checks.append(compare_detectors(ort_detector, trt_detector, images))
        except CroplineError as exc:
            skipped.append(f"tensorrt: {exc.detail}")
    return checks, skipped


def _accuracy(checkpoint: Path | None, onnx_path: Path, engine_path: Path | None, data: Path, size: int | None,
              progress: bool) -> dict[str, dict[str, float]]:
    """mAP of the reference and the export on ``data``'s val split (:mod:`cropline.export.accuracy`)."""
    from cropline.export.accuracy import backend_metrics

    runs = []
    if checkpoint is not None:
        runs.append(("torch", checkpoint, size))
    runs.append(("onnxruntime-cpu", onnx_path, None))
    if engine_path is not None:
        runs.append(("tensorrt", engine_path, None))
    out = {}
    for backend, path, img in runs:
        d = backend_metrics(path, data, backend=backend, img_size=img, progress=progress).detection
        out[backend] = {"map50": d.map50, "map50_95": d.map50_95, "precision": d.precision, "recall": d.recall}
    return out


def export_model(weights: str | Path, request: ExportRequest | None = None, out: str | Path | None = None, *,
                 check: bool = True, check_images: Sequence[str | Path] = (),
                 check_count: int = DEFAULT_CHECK_IMAGES, map_data: str | Path | None = None, force: bool = False,
                 progress: bool = True) -> ExportSummary:
    """Export ``weights`` (a ``.pt``; for ``format="engine"`` also a ``.onnx``) and check the result.

    ``out`` defaults to the weights' name with ``.onnx`` (or the engine name of
    :func:`cropline.export.tensorrt.engine_file_name`). ``map_data`` (a dataset YAML) adds the mAP of the
    reference and of the export on its val split.
    """
    from cropline.detect.backends.tensorrt_backend import import_tensorrt
    from cropline.export.tensorrt import build_engine

    request = request or ExportRequest()
    weights = Path(weights)
    if not weights.is_file():
        raise InputError("no such checkpoint or ONNX file", path=weights)
    if request.format == "engine":
        import_tensorrt()  # fail fast, before a long export, with how to get it
    paths = resolve_check_images(check_images, check_count) if check else []
    from tqdm import tqdm

    steps = 1 + (request.format == "engine") + (2 if check else 0) + (1 if check and map_data else 0)
    bar = tqdm(total=steps, desc="export", unit="step", disable=not progress, leave=False)

    def step(what: str) -> None:  # long stages show where the export is
        bar.set_postfix_str(what)
        bar.update(1)

    onnx_result = None
    engine_result = None
    tmp_dir = None
    try:
        if weights.suffix == ".onnx":
            if request.format != "engine":
                raise InputError("already an ONNX file; use --format engine to build a TensorRT engine from it",
                                 path=weights)
            onnx_path, checkpoint = weights, None
        elif weights.suffix == ".pt":
            checkpoint = weights
            bar.set_postfix_str("ONNX export")
            if request.format == "onnx":
                onnx_path = Path(out) if out else weights.with_suffix(".onnx")
                onnx_result = export_onnx(weights, onnx_path, request.onnx, force=force)
            else:
                onnx_cfg = replace(request.onnx, half=False, dynamic=False)
                onnx_path = (Path(out).with_suffix(".onnx") if out else weights.with_suffix(".onnx"))
                onnx_result = export_onnx(weights, onnx_path, onnx_cfg, force=force)
        else:
            raise InputError(f"expected a .pt checkpoint (or a .onnx for --format engine), got {weights.suffix!r}",
                             path=weights)
        step("ONNX written")
        if request.format == "engine":
            engine_out = Path(out) if out and Path(out).suffix == ".engine" else None
            engine_result = build_engine(onnx_path, engine_out, request.engine, force=force, progress=progress)
            step("engine built")
        if not check:
            return ExportSummary(engine_result.path if engine_result else onnx_path, onnx_result, engine_result, (),
                                 ("all: --no-check",), "")
        step("loading check images")
        if paths:
            images, source = _load(paths), f"{len(paths)} images ({paths[0].parent})"
        else:
            images = synthetic_check_images(check_count)
            source = f"{check_count} synthetic drone images (no --check-images given)"
        check_onnx = onnx_path
        notes: list[str] = []
        meta = onnx_result.metadata if onnx_result else None
        size = max(meta.input_hw) if meta else None
        if meta is not None and meta.output == "efficient_nms":
            # only TensorRT runs the plugin: check the same graph without it
            tmp_dir = tempfile.TemporaryDirectory(prefix="cropline-check-")
            check_onnx = Path(tmp_dir.name) / "decoded.onnx"
            export_onnx(weights, check_onnx, replace(request.onnx, nms=None))
            notes.append("checked the graph without the EfficientNMS plugin (only TensorRT runs the plugin)")
        engine_path = engine_result.path if engine_result else None
        bar.set_postfix_str(f"backends vs PyTorch on {len(images)} images")
        checks, skipped = _parity_checks(checkpoint, check_onnx, images, meta.input_hw if meta else None,
                                         engine_path)
        step("parity checked")
        accuracy = _accuracy(checkpoint, check_onnx, engine_path, Path(map_data), size, progress) if map_data else {}
        if map_data:
            step("mAP measured")
        return ExportSummary(engine_path or onnx_path, onnx_result, engine_result, tuple(checks),
                             tuple(notes + skipped), source, accuracy)
    finally:
        bar.close()
        if tmp_dir is not None:
            tmp_dir.cleanup()
