"""Files that ship with cropline, found by name from any working directory.

    resolve_shipped("calibration", "d435_paper")                 # → .../cropline/data/calibration/d435_paper.yaml
    resolve_shipped("calibration", "calibration/d435_paper.yaml")  # the README's spelling works from anywhere too
    resolve_shipped("weights", "yolov5n-maize")                  # → <checkout>/weights/yolov5n-maize.pt
    resolve_shipped("datasets", "maize_uav")                     # → .../datasets/maize_uav/recipe.yaml

Order: a path that exists (relative to the working directory, or absolute) always wins, so a user's own
``calibration/d435_paper.yaml`` shadows the shipped one. Otherwise the name is looked up

1. in the package data, ``cropline/data/<kind>/`` (the small files: camera files and dataset recipes; copies of
   the repository's ``calibration/`` and ``datasets/`` files, kept identical by ``tests/misc/test_resources.py``);
2. beside the package in a repository checkout, ``<checkout>/<kind>/`` (the weights, which are too large to be
   package data, live only here).

A name may omit the suffix (``d435_paper``, ``yolov5n-maize``) and may carry the leading folder
(``weights/yolov5n-maize.pt``). A dataset folder name (``maize_uav``) means its ``recipe.yaml``. Weights also
answer to a role (:data:`WEIGHT_ROLES`: ``forward``, ``drone``), so ``--weights forward`` and ``--detector
forward`` mean the same file everywhere.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from cropline.errors import InputError

ShippedKind = Literal["calibration", "weights", "datasets"]

#: Suffixes tried, in order, when a name has none.
SUFFIXES: dict[str, tuple[str, ...]] = {
    "calibration": (".yaml", ".yml", ".json"),
    "weights": (".pt", ".onnx", ".engine"),
    "datasets": (".yaml", ".yml"),
}
#: Role names for shipped weights: ``forward`` is the cab-camera (forward-view) model, ``drone`` the nadir model
#: trained on maize_uav tiles. The files and their model cards are in ``weights/``. A file of the role's own name
#: (``forward.pt``) wins, as any existing name does.
WEIGHT_ROLES = {"forward": "yolov5n-forward", "drone": "yolov5n-maize"}
PACKAGE_DATA = Path(__file__).resolve().parent / "data"
#: The repository checkout this package was imported from (``None`` for an installed wheel).
CHECKOUT = Path(__file__).resolve().parents[1]


def shipped_dirs(kind: ShippedKind) -> list[Path]:
    """The folders searched for ``kind``, in order (only those that exist)."""
    if kind not in SUFFIXES:
        raise ValueError(f"unknown shipped kind {kind!r}; expected one of {sorted(SUFFIXES)}")
    dirs = [PACKAGE_DATA / kind]
    if (CHECKOUT / "pyproject.toml").is_file():
        dirs.append(CHECKOUT / kind)
    return [d for d in dirs if d.is_dir()]


def _candidates(kind: str, name: str) -> list[Path]:
    rel = Path(name)
    if rel.is_absolute() or ".." in rel.parts:
        return []
    names = [rel]
    if len(rel.parts) > 1 and rel.parts[0] == kind:
        names.append(Path(*rel.parts[1:]))
    out: list[Path] = []
    for r in names:
        out.append(r)
        if not r.suffix:
            out.extend(r.with_suffix(s) for s in SUFFIXES[kind])
            if kind == "datasets":
                out.append(r / "recipe.yaml")
    return out


def find_shipped(kind: ShippedKind, name_or_path: str | Path) -> Path | None:
    """Like :func:`resolve_shipped`, but ``None`` instead of an error when nothing matches."""
    path = Path(name_or_path).expanduser()
    if path.is_file():
        return path
    for base in shipped_dirs(kind):
        for rel in _candidates(kind, str(name_or_path)):
            if (base / rel).is_file():
                return base / rel
    if kind == "weights" and str(name_or_path) in WEIGHT_ROLES:
        return find_shipped(kind, WEIGHT_ROLES[str(name_or_path)])
    return None


def list_shipped(kind: ShippedKind) -> list[str]:
    """Names (without suffix, relative to the shipped folder) of the files of ``kind`` that ship with cropline."""
    names: set[str] = set()
    for base in shipped_dirs(kind):
        for p in base.rglob("*"):
            if not p.is_file():
                continue
            if p.name == "recipe.yaml" and kind == "datasets" and p.parent != base:
                names.add(p.parent.relative_to(base).as_posix())
            elif p.suffix in SUFFIXES[kind]:
                names.add(p.relative_to(base).with_suffix("").as_posix())
    return sorted(names)


def resolve_shipped(kind: ShippedKind, name_or_path: str | Path, *, field: str | None = None) -> Path:
    """A user path when it exists, else the shipped file of that name (see the module docstring).

    Raises :class:`~cropline.errors.InputError` listing the shipped names when neither exists.
    """
    found = find_shipped(kind, name_or_path)
    if found is not None:
        return found
    if Path(name_or_path).expanduser().is_dir():
        raise InputError(f"is a folder; expected a {kind} file", path=Path(name_or_path), field=field)
    shipped = list_shipped(kind)
    if kind == "weights" and str(name_or_path) in WEIGHT_ROLES:
        raise InputError(f"{name_or_path!r} means the shipped weights {WEIGHT_ROLES[str(name_or_path)]}.pt, which "
                         "this installation lacks (weights ship in the repository checkout, not the wheel)",
                         path=Path(name_or_path), field=field, hint="pass a weights file")
    hint = f"shipped {kind}: {', '.join(shipped)}" if shipped else None
    raise InputError(f"no such file, and no shipped {kind} file of that name", path=Path(name_or_path),
                     field=field, hint=hint)


__all__ = ["SUFFIXES", "WEIGHT_ROLES", "find_shipped", "list_shipped", "resolve_shipped", "shipped_dirs"]
