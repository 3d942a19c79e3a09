"""TensorRT engines: build from the FP32 ONNX (FP16, or INT8 with a calibration set).

Loading and running an engine is the runtime's job: :mod:`cropline.detect.backends.tensorrt_backend` (which also
owns the engine file format read here and :func:`~cropline.detect.backends.tensorrt_backend.read_engine_file`).

Needs NVIDIA's ``tensorrt`` Python package (JetPack ships it on a Jetson; ``pip install tensorrt`` on an x86 CUDA
machine) and a CUDA build of torch, whose CUDA tensors serve as the device buffers (no pycuda needed). TensorRT
8.5 (JetPack 5.1) or newer: only the tensor-name API (``set_tensor_address`` / ``execute_async_v3``) is used.

Engine file. A serialized engine runs only on the TensorRT version (and GPU) that built it, and TensorRT's own
error for a mismatch is cryptic. So a cropline engine is::

    b"CRPLTRT1" | uint32 little-endian n | n bytes of ExportMetadata JSON | the serialized engine

with ``versions.tensorrt`` and ``versions.gpu`` in the metadata, and the version in the default file name
(``model.fp16.trt10.3.0.engine``). :func:`read_engine_file` refuses an engine of another TensorRT version with a
message that says how to rebuild it. Engines built elsewhere (``trtexec``, no header) load only with
``allow_foreign=True``, and then the caller must supply the metadata.

Precision. FP16 engines are built from the **FP32** ONNX with TensorRT's FP16 flag (FP16 ONNX files have been seen
to give no detections on Jetsons, so :func:`build_engine` refuses one). INT8 uses TensorRT's entropy calibrator
on images letterboxed exactly like inference (:func:`cropline.detect.nms.letterbox`), with FP16 as the fallback
for layers INT8 does not cover.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from cropline.detect.backends.metadata import ExportMetadata
from cropline.detect.backends.tensorrt_backend import ENGINE_HEADER_LEN, ENGINE_MAGIC, import_tensorrt
from cropline.errors import ConfigError, CroplineError, DependencyError, InputError
from cropline.fileio import atomic_path, check_writable

EnginePrecision = Literal["fp32", "fp16", "int8"]
#: Default builder workspace (GiB). The Xavier NX has 8 GB shared with the CPU; 2 GiB leaves room for the rest.
DEFAULT_WORKSPACE_GIB = 2.0
#: Images used for INT8 calibration when a set is given (TensorRT's guidance: about 500 representative images).
DEFAULT_CALIBRATION_IMAGES = 500


@dataclass(frozen=True)
class EngineBuildConfig:
    """How to build an engine.

    Attributes:
        precision: ``fp16`` (default), ``fp32`` or ``int8``.
        workspace_gib: builder scratch memory limit.
        calibration_images: INT8 only: images (paths) to calibrate on, letterboxed like inference.
        calibration_cache: INT8 only: read/write TensorRT's calibration table here (reused when it exists).
        dla_core: run on this DLA core (Xavier NX/AGX, Orin: 0 or 1) with GPU fallback; ``None``: GPU only.
    """

    precision: EnginePrecision = "fp16"
    workspace_gib: float = DEFAULT_WORKSPACE_GIB
    calibration_images: tuple[Path, ...] = ()
    calibration_cache: Path | None = None
    dla_core: int | None = None

    def __post_init__(self) -> None:
        if self.precision not in ("fp32", "fp16", "int8"):
            raise ConfigError(f"unknown precision {self.precision!r}; expected fp32, fp16 or int8", field="--precision")
        if self.precision == "int8" and not self.calibration_images and self.calibration_cache is None:
            raise ConfigError("INT8 needs a calibration set", field="--calib-data",
                              hint="pass --calib-data DATASET.yaml (its val images) or an image folder")


def engine_file_name(onnx_path: str | Path, precision: str, trt_version: str) -> Path:
    """``model.onnx`` → ``model.fp16.trt10.3.0.engine`` beside it: the file says what built it."""
    onnx_path = Path(onnx_path)
    return onnx_path.with_name(f"{onnx_path.stem}.{precision}.trt{trt_version}.engine")


def write_engine_file(path: str | Path, metadata: ExportMetadata, engine: bytes) -> Path:
    """Header + metadata + engine, written atomically."""
    meta = metadata.to_json().encode("utf-8")
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(ENGINE_MAGIC + ENGINE_HEADER_LEN.pack(len(meta)) + meta)
        fh.write(engine)
    return Path(path)


def calibration_batches(images: Sequence[Path], input_hw: tuple[int, int], pad_value: int) -> Iterator[np.ndarray]:
    """Calibration inputs ``(1, 3, H, W)`` float32, preprocessed exactly as at inference."""
    from cropline.datasets.images import read_image_bgr
    from cropline.detect.nms import letterbox, to_input_array

    for path in images:
        yield to_input_array(letterbox(read_image_bgr(path), input_hw, pad_value=pad_value).image)


def _entropy_calibrator(trt, batches: Iterator[np.ndarray], input_shape: tuple[int, ...], cache: Path | None):
    """A ``trt.IInt8EntropyCalibrator2`` feeding ``batches`` through a CUDA torch buffer."""
    import torch

    class Calibrator(trt.IInt8EntropyCalibrator2):
        def __init__(self) -> None:
            super().__init__()
            self.device_input = torch.empty(input_shape, dtype=torch.float32, device="cuda")
            self.batches = batches

        def get_batch_size(self) -> int:
            return 1

        def get_batch(self, names):  # noqa: ARG002 - TensorRT's signature
            try:
                batch = next(self.batches)
            except StopIteration:
                return None
            self.device_input.copy_(torch.from_numpy(batch))
            return [int(self.device_input.data_ptr())]

        def read_calibration_cache(self):
            return cache.read_bytes() if cache is not None and cache.is_file() else None

        def write_calibration_cache(self, data) -> None:
            if cache is not None:
                with atomic_path(cache) as tmp:
                    tmp.write_bytes(bytes(data))

    return Calibrator()


@dataclass(frozen=True)
class EngineBuild:
    """What :func:`build_engine` wrote: the file, its metadata and how long the build took (s)."""

    path: Path
    metadata: ExportMetadata
    seconds: float


def build_engine(onnx_path: str | Path, out_path: str | Path | None = None, config: EngineBuildConfig | None = None,
                 *, force: bool = False, progress: bool = True) -> EngineBuild:
    """Build a TensorRT engine from a cropline FP32 ONNX; ``out_path`` defaults to :func:`engine_file_name`."""
    import time

    from cropline.detect.backends.detector import onnx_metadata

    config = config or EngineBuildConfig()
    onnx_path = Path(onnx_path)
    meta = onnx_metadata(onnx_path)
    if meta.precision != "fp32":
        raise InputError(f"this ONNX is {meta.precision}; build engines from the FP32 export (FP16 ONNX files have "
                         "been seen to give no detections on Jetsons)", path=onnx_path,
                         hint="export again without --half; TensorRT's FP16 mode does the conversion")
    if meta.dynamic:
        raise InputError("a --dynamic ONNX builds no static engine", path=onnx_path, hint="export without --dynamic")
    trt = import_tensorrt()
    import torch

    if not torch.cuda.is_available():
        raise DependencyError("TensorRT needs a CUDA build of torch with a visible GPU (torch.cuda.is_available() is "
                              "False)", hint="on a Jetson install NVIDIA's torch wheel for your JetPack")
    version = trt.__version__
    out_path = Path(out_path) if out_path else engine_file_name(onnx_path, config.precision, version)
    check_writable(out_path, force=force)
    logger = trt.Logger(trt.Logger.INFO if progress else trt.Logger.WARNING)
    trt.init_libnvinfer_plugins(logger, "")  # EfficientNMS_TRT lives in the plugin library
    builder = trt.Builder(logger)
    major = int(version.split(".")[0])
    flags = 0 if major >= 10 else 1 << int(trt.NetworkDefinitionCreationFlag.EXPLICIT_BATCH)
    network = builder.create_network(flags)
    parser = trt.OnnxParser(network, logger)
    if not parser.parse(onnx_path.read_bytes()):
        errors = "; ".join(str(parser.get_error(i)) for i in range(parser.num_errors))
        raise CroplineError(f"TensorRT's ONNX parser rejected the graph: {errors[:500]}", path=onnx_path)
    bconfig = builder.create_builder_config()
    bconfig.set_memory_pool_limit(trt.MemoryPoolType.WORKSPACE, int(config.workspace_gib * (1 << 30)))
    if config.precision in ("fp16", "int8"):
        if not builder.platform_has_fast_fp16:
            raise CroplineError("this GPU has no fast FP16; build with --precision fp32")
        bconfig.set_flag(trt.BuilderFlag.FP16)
    if config.precision == "int8":
        bconfig.set_flag(trt.BuilderFlag.INT8)
        shape = (1, 3, *meta.input_hw)
        images = config.calibration_images[:DEFAULT_CALIBRATION_IMAGES]
        bconfig.int8_calibrator = _entropy_calibrator(
            trt, calibration_batches(images, meta.input_hw, meta.letterbox.pad_value), shape, config.calibration_cache)
    if config.dla_core is not None:
        bconfig.default_device_type = trt.DeviceType.DLA
        bconfig.DLA_core = int(config.dla_core)
        bconfig.set_flag(trt.BuilderFlag.GPU_FALLBACK)
    start = time.perf_counter()
    serialized = builder.build_serialized_network(network, bconfig)
    if serialized is None:
        raise CroplineError("TensorRT could not build the engine (see the log above)", path=onnx_path)
    gpu = torch.cuda.get_device_name(0)
    engine_meta = meta.replace(precision=config.precision,
                               versions={**meta.versions, "tensorrt": version, "gpu": gpu,
                                         "compute_capability": ".".join(map(str, torch.cuda.get_device_capability(0)))},
                               source={**meta.source, "onnx": onnx_path.name})
    write_engine_file(out_path, engine_meta, bytes(serialized))
    return EngineBuild(out_path, engine_meta, time.perf_counter() - start)
