"""What the benchmark scripts share for their output: the result as JSON on stdout and, when asked, in a file."""

from __future__ import annotations

import json
from pathlib import Path


def emit_json(result: object, out: Path | None) -> None:
    """Print ``result`` as indented JSON and, with ``out``, write the same text there atomically (a killed run
    leaves the previous file, never half of one)."""
    text = json.dumps(result, indent=2)
    print(text)
    if out is not None:
        from cropline.fileio import atomic_open

        with atomic_open(out) as fh:
            fh.write(text + "\n")
