"""The TensorRT runtime: load a cropline ``.engine`` file and run it (building one is :mod:`cropline.export.tensorrt`).

Needs NVIDIA's ``tensorrt`` Python package (JetPack ships it on a Jetson; ``pip install tensorrt`` on an x86 CUDA
machine) and a CUDA build of torch, whose CUDA tensors serve as the device buffers (no pycuda needed). TensorRT
8.5 (JetPack 5.1) or newer: only the tensor-name API (``set_tensor_address`` / ``execute_async_v3``) is used.

Engine file. A serialized engine runs only on the TensorRT version (and GPU) that built it, and TensorRT's own
error for a mismatch is cryptic. So a cropline engine is::

    b"CRPLTRT1" | uint32 little-endian n | n bytes of ExportMetadata JSON | the serialized engine

with ``versions.tensorrt`` and ``versions.gpu`` in the metadata. :func:`read_engine_file` refuses an engine of
another TensorRT version with a message that says how to rebuild it. Engines built elsewhere (``trtexec``, no
header) load only with ``allow_foreign=True``, and then the caller must supply the metadata.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from cropline.detect.backends.base import NmsGraphOutput
from cropline.detect.backends.metadata import ExportMetadata
from cropline.errors import ConfigError, CroplineError, DependencyError, InputError

ENGINE_MAGIC = b"CRPLTRT1"
ENGINE_HEADER_LEN = struct.Struct("<I")
TENSORRT_HINT = ("TensorRT comes with NVIDIA JetPack on a Jetson (`sudo apt install nvidia-jetpack`, then "
                 "`python3 -c 'import tensorrt'`); on an x86 CUDA machine `pip install tensorrt` — "
                 "see docs/jetson.md")


def import_tensorrt():
    """``import tensorrt``, or a :class:`~cropline.errors.DependencyError` that says how to get it."""
    try:
        import tensorrt as trt
    except ImportError:
        raise DependencyError("the tensorrt Python package is not installed", hint=TENSORRT_HINT) from None
    return trt


def read_engine_file(path: str | Path, *, allow_foreign: bool = False) -> tuple[ExportMetadata | None, bytes]:
    """Split a cropline engine file into its metadata and the serialized engine.

    A file without the cropline header is refused unless ``allow_foreign`` (then the metadata is ``None``).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("no such engine file", path=path)
    data = path.read_bytes()
    if not data.startswith(ENGINE_MAGIC):
        if allow_foreign:
            return None, data
        raise InputError("not a cropline engine (no metadata header); its TensorRT version cannot be checked",
                         path=path, hint="build it with `cropline export MODEL.onnx --format engine`")
    start = len(ENGINE_MAGIC) + ENGINE_HEADER_LEN.size
    if len(data) < start:
        raise InputError("truncated engine file", path=path)
    (n,) = ENGINE_HEADER_LEN.unpack_from(data, len(ENGINE_MAGIC))
    if len(data) < start + n:
        raise InputError("truncated engine file", path=path)
    meta = ExportMetadata.from_json(data[start:start + n].decode("utf-8"), where=str(path))
    return meta, data[start + n:]


def check_engine_version(metadata: ExportMetadata, running_version: str, *, path: str | Path | None = None) -> None:
    """Refuse an engine built by another TensorRT version (engines are not portable across versions)."""
    built = metadata.versions.get("tensorrt")
    if not built:
        raise ConfigError("engine metadata has no TensorRT version", path=path, field="versions.tensorrt")
    if built != running_version:
        raise ConfigError(f"this engine was built by TensorRT {built} but this machine has TensorRT "
                          f"{running_version}; engines only run on the version (and GPU) that built them",
                          path=path, hint="rebuild it here: cropline export MODEL.onnx --format engine")



class TensorRTBackend:
    """A cropline engine file, run with torch CUDA tensors as the I/O buffers."""

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        meta, blob = read_engine_file(path)
        trt = import_tensorrt()
        check_engine_version(meta, trt.__version__, path=path)
        import torch

        if not torch.cuda.is_available():
            raise DependencyError("TensorRT engines need a visible CUDA GPU and a CUDA build of torch",
                                  hint=TENSORRT_HINT)
        self.torch = torch
        self.metadata = meta
        logger = trt.Logger(trt.Logger.WARNING)
        trt.init_libnvinfer_plugins(logger, "")
        self.runtime = trt.Runtime(logger)
        self.engine = self.runtime.deserialize_cuda_engine(blob)
        if self.engine is None:
            raise CroplineError("TensorRT could not deserialize this engine (another GPU?)", path=path,
                                hint="rebuild it on this device")
        self.context = self.engine.create_execution_context()
        self.stream = torch.cuda.Stream()
        self.buffers: dict[str, torch.Tensor] = {}
        self.input_name = ""
        self.output_names: list[str] = []
        for i in range(self.engine.num_io_tensors):
            name = self.engine.get_tensor_name(i)
            shape = tuple(self.engine.get_tensor_shape(name))
            dtype = torch.from_numpy(np.empty(0, dtype=trt.nptype(self.engine.get_tensor_dtype(name)))).dtype
            self.buffers[name] = torch.empty(shape, dtype=dtype, device="cuda")
            self.context.set_tensor_address(name, int(self.buffers[name].data_ptr()))
            if self.engine.get_tensor_mode(name) == trt.TensorIOMode.INPUT:
                self.input_name = name
            else:
                self.output_names.append(name)
        self.input_hw = meta.input_hw
        self.name = f"tensorrt-{meta.precision}"

    def run(self, input_nchw: np.ndarray):
        torch = self.torch
        with torch.cuda.stream(self.stream):
            self.buffers[self.input_name].copy_(torch.from_numpy(input_nchw), non_blocking=False)
            self.context.execute_async_v3(self.stream.cuda_stream)
            outs = {n: self.buffers[n].float().cpu().numpy() if self.buffers[n].is_floating_point()
                    else self.buffers[n].cpu().numpy() for n in self.output_names}
        self.stream.synchronize()
        if self.metadata.output == "efficient_nms":
            return NmsGraphOutput(int(outs["num_dets"].reshape(-1)[0]), outs["det_boxes"][0], outs["det_scores"][0],
                                  outs["det_classes"][0])
        return outs[self.output_names[0]]
