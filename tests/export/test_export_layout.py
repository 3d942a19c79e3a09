"""Layout: the runtime (cropline.detect.backends) never imports the export tooling, and no module cycles."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import cropline

PACKAGE = Path(cropline.__file__).resolve().parent


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def test_runtime_does_not_import_export_tooling():
    offenders = {}
    for path in (PACKAGE / "detect").rglob("*.py"):
        bad = sorted(m for m in _imports(path) if m == "cropline.export" or m.startswith("cropline.export."))
        if bad:
            offenders[_module_name(path)] = bad
    assert not offenders, f"cropline.detect must not import cropline.export: {offenders}"


def test_no_import_cycle_between_detect_and_export():
    graph = {}
    for sub in ("detect", "export"):
        for path in (PACKAGE / sub).rglob("*.py"):
            graph[_module_name(path)] = {m for m in _imports(path) if m.startswith("cropline.")}

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        for nxt in graph.get(start, ()):
            if nxt == goal:
                return True
            if nxt not in seen:
                seen.add(nxt)
                if reaches(nxt, goal, seen):
                    return True
        return False

    cycles = sorted(m for m in graph if reaches(m, m, set()))
    assert not cycles, f"import cycles through: {cycles}"


def test_every_backend_and_export_module_imports_fresh():
    """Each module imported first in a fresh interpreter state (catches order-dependent cycles)."""
    modules = sorted(_module_name(p) for sub in ("detect/backends", "export") for p in (PACKAGE / sub).glob("*.py"))
    code = (
        "import importlib, sys\n"
        f"mods = {modules!r}\n"
        "for m in mods:\n"
        "    for k in [k for k in sys.modules if k == 'cropline' or k.startswith('cropline.')]:\n"
        "        del sys.modules[k]\n"
        "    importlib.import_module(m)\n"
        "print('ok', len(mods))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.startswith("ok")
