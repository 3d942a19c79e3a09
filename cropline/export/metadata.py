"""Writing an :class:`~cropline.detect.backends.metadata.ExportMetadata` into an ONNX file.

The record itself, and reading it back, belong to the runtime (:mod:`cropline.detect.backends.metadata`); this
module adds what only the exporter needs: the ``metadata_props`` entries. The key ``cropline`` holds the whole
record as JSON, and a few flat keys (``names``, ``stride``, ``imgsz``, ``letterbox``) repeat the essentials for
tools that read ultralytics-style metadata.
"""

from __future__ import annotations

import dataclasses
import json

from cropline.detect.backends.metadata import METADATA_KEY, ExportMetadata


def onnx_props(metadata: ExportMetadata) -> dict[str, str]:
    """``metadata_props`` entries: the full record plus flat ultralytics-style keys."""
    return {
        METADATA_KEY: metadata.to_json(),
        "names": json.dumps(dict(enumerate(metadata.names))),
        "stride": str(metadata.stride),
        "imgsz": json.dumps(list(metadata.input_hw)),
        "letterbox": json.dumps(dataclasses.asdict(metadata.letterbox)),
        "task": "detect",
    }


def write_onnx_metadata(model, metadata: ExportMetadata) -> None:
    """Replace ``model``'s ``metadata_props`` entries that :func:`onnx_props` writes (in place)."""
    props = onnx_props(metadata)
    keep = [(p.key, p.value) for p in model.metadata_props if p.key not in props]
    del model.metadata_props[:]
    for key, value in [*keep, *props.items()]:
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
