"""The ONNX Runtime backend: an ONNX file with one or more execution providers, run through an I/O binding."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cropline.errors import DependencyError, InputError

_ORT_PROVIDERS = {"cpu": "CPUExecutionProvider", "cuda": "CUDAExecutionProvider",
                  "tensorrt": "TensorrtExecutionProvider"}
ORT_GPU_HINT = ("install onnxruntime-gpu (x86 + CUDA), or on a Jetson the onnxruntime-gpu wheel for your JetPack "
                "from the Jetson Zoo (see docs/jetson.md)")



def _ort_input_dtype(type_name: str) -> np.dtype:
    return np.dtype(np.float16) if type_name == "tensor(float16)" else np.dtype(np.float32)


class OnnxRuntimeBackend:
    """An ONNX file in ONNX Runtime with one or more execution providers, run through an I/O binding."""

    def __init__(self, path: str | Path, *, providers: tuple[str, ...] = ("cpu",), threads: int | None = None,
                 spin: bool = True, cache_dir: str | Path | None = None) -> None:
        import onnxruntime as ort

        path = Path(path)
        available = ort.get_available_providers()
        chosen = []
        for p in providers:
            if p not in _ORT_PROVIDERS:
                raise InputError(f"unknown ONNX Runtime provider {p!r}; expected one of {sorted(_ORT_PROVIDERS)}",
                                 field="--backend")
            full = _ORT_PROVIDERS[p]
            if full not in available:
                raise DependencyError(f"ONNX Runtime here has no {full} (available: {', '.join(available)})",
                                      hint=ORT_GPU_HINT)
            if p == "tensorrt":
                cache = Path(cache_dir) if cache_dir else path.parent
                chosen.append((full, {"trt_fp16_enable": True, "trt_engine_cache_enable": True,
                                      "trt_engine_cache_path": str(cache)}))
            else:
                chosen.append(full)
        if "CPUExecutionProvider" not in [c if isinstance(c, str) else c[0] for c in chosen]:
            chosen.append("CPUExecutionProvider")  # fallback for nodes a GPU provider does not take
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.inter_op_num_threads = 1
        if threads:
            options.intra_op_num_threads = int(threads)
        if not spin:  # idle pool threads sleep instead of spinning: faster on a CPU shared with other work
            options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(path), sess_options=options, providers=chosen)
        except Exception as exc:  # ORT raises its own exception types; name the file and the reason
            raise InputError(f"ONNX Runtime cannot load this model: {str(exc).splitlines()[0][:300]}",
                             path=path) from None
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(outputs) != 1:
            names = [o.name for o in outputs]
            hint = "an EfficientNMS graph runs on TensorRT only (--backend tensorrt)" if len(outputs) == 4 else None
            raise InputError(f"expected one input and one decoded output, got {len(inputs)} and {names}",
                             path=path, hint=hint)
        self.input_name, self.output_name = inputs[0].name, outputs[0].name
        self.input_dtype = _ort_input_dtype(inputs[0].type)
        shape = inputs[0].shape
        self.input_hw = tuple(d if isinstance(d, int) else 0 for d in shape[2:4])
        self.static = all(isinstance(d, int) and d > 0 for d in (*shape, *outputs[0].shape))
        used = self.session.get_providers()
        self.name = "onnxruntime-" + "+".join(p.replace("ExecutionProvider", "").lower() for p in used[:1])
        self.providers = tuple(used)
        self._binding = self.session.io_binding()
        self._out = None
        if self.static:
            out_dtype = _ort_input_dtype(outputs[0].type)
            self._out = np.empty(outputs[0].shape, dtype=out_dtype)
            self._binding.bind_ortvalue_output(self.output_name, ort.OrtValue.ortvalue_from_numpy(self._out))
        else:
            self._binding.bind_output(self.output_name)

    def run(self, input_nchw: np.ndarray) -> np.ndarray:
        x = input_nchw if input_nchw.dtype == self.input_dtype else input_nchw.astype(self.input_dtype)
        self._binding.bind_cpu_input(self.input_name, np.ascontiguousarray(x))
        self.session.run_with_iobinding(self._binding)
        out = self._out if self._out is not None else self._binding.copy_outputs_to_cpu()[0]
        return out if out.dtype == np.float32 else out.astype(np.float32)
