"""Graph checks for deployment: what TensorRT on a Jetson (and OpenCV DNN) will refuse or run slowly.

The SPEC's export pitfalls, each a check on an ``onnx.ModelProto``:

* **ScatterND** — an in-place slice write in the head (``y[..., :2] = ...``) exports as ScatterND, which older
  TensorRT versions reject and newer ones run slowly;
* **dynamic Resize / Range inputs** — a Resize whose ``roi``/``scales``/``sizes`` or a Range whose
  ``start``/``limit``/``delta`` depend on run-time data or shapes (grids built from ``x.shape``, upsampling to
  ``x.shape``) needs shape tensors in TensorRT and breaks static engine building;
* **static input** — the input is exactly ``1 × 3 × H × W`` with numbers, no symbolic dimensions;
* ops TensorRT has no importer for (``Im2Col`` from ``nn.Unfold``) and the data-dependent ones (``NonZero``,
  ``Loop``, ``If``) that force dynamic shapes.

"Constant" below means computable before run time: an initializer, a ``Constant`` node, the ``Shape`` of a
tensor whose shape is static, or any node fed only by constants. :func:`inspect_graph` says separately whether a
Resize's parameters are still unfolded chains (harmless, but a sign the simplifier did not run).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

#: Ops that TensorRT's ONNX parser cannot import, or that make shapes data-dependent.
UNSUPPORTED_OPS = frozenset({"Im2Col", "Col2Im", "NonZero", "Loop", "If", "Scan", "Unique", "SequenceConstruct"})
#: Resize inputs after the data tensor (roi, scales, sizes) and all Range inputs must be constant.
RESIZE_PARAM_SLICE = slice(1, None)
#: A valid detector input: one image, three channels.
STATIC_BATCH, IMAGE_CHANNELS = 1, 3


@dataclass(frozen=True)
class TensorInfo:
    """A graph input or output: name, shape (ints, or strings for symbolic dims) and element type name."""

    name: str
    shape: tuple[int | str, ...]
    dtype: str

    @property
    def is_static(self) -> bool:
        return all(isinstance(d, int) and d > 0 for d in self.shape)


@dataclass(frozen=True)
class GraphReport:
    """The result of :func:`inspect_graph`.

    Attributes:
        opset: default-domain opset.
        op_counts: op type → count (custom domains as ``domain::op``).
        inputs, outputs: :class:`TensorInfo` per graph input/output.
        scatter_nd: nodes of type ScatterND.
        dynamic_resize: names of Resize nodes with a run-time-dependent roi/scales/sizes.
        dynamic_range: names of Range nodes with a run-time-dependent input.
        unfolded_resize: names of Resize nodes whose parameters are constant but still computed by nodes.
        unsupported: names of nodes in :data:`UNSUPPORTED_OPS`.
        dynamic_tensors: intermediate tensors whose inferred shape is not fully static.
        plugins: custom-domain nodes (e.g. ``TRT::EfficientNMS_TRT``); only TensorRT runs these.
    """

    opset: int
    op_counts: dict[str, int]
    inputs: tuple[TensorInfo, ...]
    outputs: tuple[TensorInfo, ...]
    scatter_nd: tuple[str, ...]
    dynamic_resize: tuple[str, ...]
    dynamic_range: tuple[str, ...]
    unfolded_resize: tuple[str, ...]
    unsupported: tuple[str, ...]
    dynamic_tensors: int
    plugins: tuple[str, ...]

    @property
    def static_input(self) -> bool:
        """One input of shape ``(1, 3, H, W)`` with numeric dims."""
        if len(self.inputs) != 1:
            return False
        shape = self.inputs[0].shape
        return (self.inputs[0].is_static and len(shape) == 4 and shape[0] == STATIC_BATCH
                and shape[1] == IMAGE_CHANNELS)

    def problems(self, *, require_static: bool = True) -> list[str]:
        """Human-readable list of what would stop a static TensorRT build (empty: deployable)."""
        out = []
        if self.scatter_nd:
            out.append(f"{len(self.scatter_nd)} ScatterND node(s) (in-place slice writes): {self.scatter_nd[:3]}")
        if self.dynamic_resize:
            out.append(f"Resize with run-time scales/sizes: {self.dynamic_resize[:3]}")
        if self.dynamic_range:
            out.append(f"Range with run-time inputs: {self.dynamic_range[:3]}")
        if self.unsupported:
            out.append(f"ops TensorRT cannot import or that make shapes data-dependent: {self.unsupported[:3]}")
        if require_static and not self.static_input:
            shapes = [i.shape for i in self.inputs]
            out.append(f"input is not a static (1, 3, H, W): {shapes}")
        return out

    def summary(self) -> str:
        ops = ", ".join(f"{k} {v}" for k, v in sorted(self.op_counts.items(), key=lambda kv: -kv[1])[:8])
        ins = "; ".join(f"{i.name} {list(i.shape)} {i.dtype}" for i in self.inputs)
        outs = "; ".join(f"{o.name} {list(o.shape)} {o.dtype}" for o in self.outputs)
        return (f"opset {self.opset}, {sum(self.op_counts.values())} nodes ({ops}, …); in: {ins}; out: {outs}; "
                f"ScatterND {len(self.scatter_nd)}, dynamic Resize {len(self.dynamic_resize)}, "
                f"dynamic Range {len(self.dynamic_range)}, dynamic tensors {self.dynamic_tensors}")


def _tensor_info(value_info) -> TensorInfo:
    import onnx

    t = value_info.type.tensor_type
    shape = tuple(d.dim_value if d.HasField("dim_value") else (d.dim_param or "?") for d in t.shape.dim)
    return TensorInfo(value_info.name, shape, onnx.TensorProto.DataType.Name(t.elem_type).lower())


def inspect_graph(model) -> GraphReport:
    """Check an ``onnx.ModelProto`` (or a path to one); see the module docstring for what is checked."""
    import onnx

    if isinstance(model, str | Path):
        model = onnx.load(str(model), load_external_data=False)
    graph = model.graph
    opset = next((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), 0)
    inferred = onnx.shape_inference.infer_shapes(model, data_prop=True)
    static_shape: dict[str, bool] = {}
    for vi in (*inferred.graph.value_info, *inferred.graph.input, *inferred.graph.output):
        dims = vi.type.tensor_type.shape.dim
        static_shape[vi.name] = vi.type.tensor_type.HasField("shape") and all(d.HasField("dim_value") for d in dims)
    dynamic_tensors = sum(1 for vi in inferred.graph.value_info if not static_shape.get(vi.name, False))

    const: set[str] = {init.name for init in graph.initializer} - {i.name for i in graph.input}
    direct: set[str] = set(const)  # initializers and Constant outputs (folded)
    producer = {}
    for node in graph.node:
        for o in node.output:
            producer[o] = node
        is_const = (node.op_type == "Constant"
                    or (node.op_type == "Shape" and static_shape.get(node.input[0], False))
                    or (node.domain in ("", "ai.onnx") and node.input
                        and all(not n or n in const for n in node.input)))
        if is_const:
            const.update(node.output)
        if node.op_type == "Constant":
            direct.update(node.output)

    def params_of(node, which: slice) -> list[str]:
        return [n for n in list(node.input)[which] if n]

    scatter, dyn_resize, dyn_range, unfolded, unsupported, plugins = [], [], [], [], [], []
    counts: Counter[str] = Counter()
    for node in graph.node:
        key = node.op_type if node.domain in ("", "ai.onnx") else f"{node.domain}::{node.op_type}"
        counts[key] += 1
        name = node.name or node.output[0]
        if node.domain not in ("", "ai.onnx"):
            plugins.append(f"{node.domain}::{node.op_type}")
        if node.op_type.startswith("ScatterND"):
            scatter.append(name)
        elif node.op_type == "Resize":
            params = params_of(node, RESIZE_PARAM_SLICE)
            if any(p not in const for p in params):
                dyn_resize.append(name)
            elif any(p not in direct for p in params):
                unfolded.append(name)
        elif node.op_type == "Range":
            if any(p not in const for p in params_of(node, slice(None))):
                dyn_range.append(name)
        if node.op_type in UNSUPPORTED_OPS:
            unsupported.append(name)
    return GraphReport(
        opset=opset, op_counts=dict(counts),
        inputs=tuple(_tensor_info(i) for i in graph.input if i.name not in {x.name for x in graph.initializer}),
        outputs=tuple(_tensor_info(o) for o in graph.output),
        scatter_nd=tuple(scatter), dynamic_resize=tuple(dyn_resize), dynamic_range=tuple(dyn_range),
        unfolded_resize=tuple(unfolded), unsupported=tuple(unsupported), dynamic_tensors=dynamic_tensors,
        plugins=tuple(plugins))
