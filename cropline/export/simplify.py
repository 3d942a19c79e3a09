"""Graph simplification with onnx's own tools: constant folding, Identity removal, dead-code elimination.

Why: the TorchScript exporter leaves hundreds of ``Constant`` nodes and small shape-arithmetic chains (the pads of
``F.pad``, the target shapes of ``reshape`` computed from ``x.shape``). TensorRT folds most of them itself, but a
graph whose Resize scales or Pad amounts come out of a ``Shape → Gather → Concat`` chain is exactly what trips
older TensorRT parsers and what :mod:`cropline.export.inspect` flags. onnxsim/onnxslim would do this; they are
not dependencies, so this module does the safe subset:

* ``Constant`` nodes become initializers;
* ``Shape`` of a tensor whose shape is fully static (after onnx shape inference) becomes a constant;
* any deterministic node whose inputs are all constants is evaluated once with
  :class:`onnx.reference.ReferenceEvaluator` and replaced by its result (up to ``max_folded_elements`` per
  output, so a folded broadcast cannot blow up the file);
* ``Identity`` nodes are bypassed; nodes whose outputs nobody uses, and unused initializers, are dropped.

The numerics do not change: every folded value is what the node computed at run time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Ops never folded even when their inputs are constant (random or stateful).
NON_FOLDABLE_OPS = frozenset({"RandomNormal", "RandomNormalLike", "RandomUniform", "RandomUniformLike",
                              "Multinomial", "Bernoulli", "Dropout"})
#: Largest folded output (elements); bigger results stay as nodes.
DEFAULT_MAX_FOLDED_ELEMENTS = 1 << 20


@dataclass(frozen=True)
class SimplifyReport:
    """What :func:`simplify_model` did (node counts before/after and per rule)."""

    nodes_before: int
    nodes_after: int
    constants_to_initializers: int
    folded: int
    shapes_folded: int
    identities_removed: int
    dead_removed: int


def _static_shapes(model) -> dict[str, tuple[int, ...]]:
    """Tensor name → fully static shape, from onnx shape inference (tensors with any unknown dim are left out)."""
    import onnx

    inferred = onnx.shape_inference.infer_shapes(model, data_prop=True)
    shapes: dict[str, tuple[int, ...]] = {}
    for vi in (*inferred.graph.value_info, *inferred.graph.input, *inferred.graph.output):
        t = vi.type.tensor_type
        if not t.HasField("shape"):
            continue
        dims = tuple(d.dim_value if d.HasField("dim_value") else -1 for d in t.shape.dim)
        if all(d >= 0 for d in dims):
            shapes[vi.name] = dims
    for init in inferred.graph.initializer:
        shapes[init.name] = tuple(init.dims)
    return shapes


def _evaluate(node, values: dict[str, np.ndarray], opsets: dict[str, int]) -> list[np.ndarray] | None:
    from onnx.reference import ReferenceEvaluator

    try:
        ev = ReferenceEvaluator(node, opsets=opsets)
        feeds = {name: values[name] for name in node.input if name}
        return [np.asarray(v) for v in ev.run(None, feeds)]
    except Exception:  # an op the reference runtime lacks: leave the node alone
        return None


def simplify_model(model, *, max_folded_elements: int = DEFAULT_MAX_FOLDED_ELEMENTS):
    """Return a simplified copy of ``model`` (an ``onnx.ModelProto``) and a :class:`SimplifyReport`."""
    import onnx
    from onnx import numpy_helper

    model = onnx.ModelProto.FromString(model.SerializeToString())
    graph = model.graph
    opsets = {o.domain or "": o.version for o in model.opset_import}
    nodes_before = len(graph.node)
    graph_outputs = {o.name for o in graph.output}
    overridable = {i.name for i in graph.input}  # an initializer that is also an input can be fed at run time
    values: dict[str, np.ndarray] = {init.name: numpy_helper.to_array(init) for init in graph.initializer
                                     if init.name not in overridable}
    new_inits: dict[str, np.ndarray] = {}
    shapes = _static_shapes(model)
    rename: dict[str, str] = {}
    kept = []
    n_const = n_fold = n_shape = n_ident = 0
    for node in graph.node:
        for i, name in enumerate(node.input):  # follow bypassed Identities
            if name in rename:
                node.input[i] = rename[name]
        if node.domain not in ("", "ai.onnx"):
            kept.append(node)
            continue
        if node.op_type == "Constant":
            out = _evaluate(node, values, opsets)
            if out is not None:
                values[node.output[0]] = new_inits[node.output[0]] = out[0]
                n_const += 1
                continue
        if node.op_type == "Identity" and node.output[0] not in graph_outputs:
            rename[node.output[0]] = node.input[0]
            n_ident += 1
            continue
        if node.op_type == "Shape" and node.input[0] in shapes:
            dims = np.asarray(shapes[node.input[0]], dtype=np.int64)
            attrs = {a.name: a.i for a in node.attribute}
            start, end = attrs.get("start", 0), attrs.get("end", len(dims))
            values[node.output[0]] = new_inits[node.output[0]] = dims[start:end]
            n_shape += 1
            continue
        inputs = [name for name in node.input if name]
        if (node.op_type not in NON_FOLDABLE_OPS and inputs and all(name in values for name in inputs)
                and not any(o in graph_outputs for o in node.output)):
            out = _evaluate(node, values, opsets)
            if out is not None and all(v.size <= max_folded_elements for v in out):
                for name, value in zip(node.output, out, strict=False):
                    values[name] = new_inits[name] = value
                n_fold += 1
                continue
        kept.append(node)

    # Dead-code elimination, last node first.
    used = set(graph_outputs)
    live = []
    for node in reversed(kept):
        if any(o in used for o in node.output):
            live.append(node)
            used.update(name for name in node.input if name)
    live.reverse()
    n_dead = len(kept) - len(live)
    del graph.node[:]
    graph.node.extend(live)
    inits = [init for init in graph.initializer if init.name in used]
    inits += [numpy_helper.from_array(np.array(v, order="C"), name) for name, v in new_inits.items() if name in used]
    del graph.initializer[:]
    graph.initializer.extend(inits)
    del graph.value_info[:]  # stale after folding; re-inferred below
    model = onnx.shape_inference.infer_shapes(model)
    report = SimplifyReport(nodes_before, len(model.graph.node), n_const, n_fold, n_shape, n_ident, n_dead)
    return model, report
