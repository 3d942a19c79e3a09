"""The dataset YAML that ``cropline train`` / ``val`` read: the YOLOv5/ultralytics layout.

.. code-block:: yaml

    path: .                 # dataset root; relative paths resolve against this file's folder
    train: images/train     # a folder of images (searched recursively), a .txt list of images, or a list of either
    val: images/val
    test: images/test       # optional
    nc: 1
    names: [maize]          # or {0: maize}
    counts: {train: {images: 2520, boxes: 31000}, ...}   # informational, written by `cropline dataset split`

Labels are found per image with :func:`cropline.datasets.formats.label_path_for_image` (last ``images`` folder →
``labels``, suffix → ``.txt``). In a ``.txt`` list, a line starting with ``./`` is relative to the list's
folder (ultralytics' rule); any other relative line is relative to the dataset root.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from cropline.errors import ConfigError
from cropline.fileio import atomic_open

#: The split names, in the order they are written and reported.
SPLITS: tuple[str, ...] = ("train", "val", "test")


@dataclass(frozen=True)
class DatasetSpec:
    """A dataset as the trainer sees it.

    Attributes:
        root: absolute dataset root.
        splits: split name → absolute image paths, sorted; a split absent from the YAML maps to ``()``.
        names: class names, index = class id.
        counts: the informational ``counts`` block, ``{}`` when absent.
        yaml_path: the file this was read from.
    """

    root: Path
    splits: Mapping[str, tuple[Path, ...]]
    names: tuple[str, ...]
    counts: Mapping[str, Mapping[str, int]] = field(default_factory=dict)
    yaml_path: Path | None = None

    @property
    def nc(self) -> int:
        return len(self.names)

    def images(self, split: str) -> tuple[Path, ...]:
        if split not in self.splits:
            raise ConfigError(f"no split {split!r}; the dataset has {sorted(self.splits)}", path=self.yaml_path)
        return self.splits[split]


def load_dataset_yaml(path: str | Path) -> DatasetSpec:
    """Read a dataset YAML and list the images of each split (see the module docstring for the layout)."""
    from cropline.datasets.images import is_image

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read dataset YAML: {exc.strerror}", path=path) from None
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        raise ConfigError(f"not valid YAML: {getattr(exc, 'problem', exc)}", path=path,
                          line=None if line is None else line + 1) from None
    if not isinstance(data, dict):
        raise ConfigError("expected a mapping with path/train/val/names", path=path)
    root = Path(data.get("path") or ".")
    root = (path.parent / root).resolve() if not root.is_absolute() else root
    names = _names(data, path)
    if "train" not in data:
        raise ConfigError("missing key", path=path, field="train", hint="e.g. train: images/train")
    splits: dict[str, tuple[Path, ...]] = {}
    for split in SPLITS:
        entry = data.get(split)
        splits[split] = () if entry in (None, "") else tuple(sorted(_list_split(entry, root, path, split, is_image)))
    for key, entry in data.items():  # extra splits (e.g. 'holdout') are kept too
        if key not in splits and key not in ("path", "nc", "names", "counts", "download") and isinstance(entry, str):
            splits[key] = tuple(sorted(_list_split(entry, root, path, key, is_image)))
    counts = data.get("counts") or {}
    return DatasetSpec(root=root, splits=splits, names=names, counts=counts, yaml_path=path.resolve())


def _names(data: dict, path: Path) -> tuple[str, ...]:
    raw = data.get("names")
    if raw is None:
        raise ConfigError("missing key", path=path, field="names", hint="e.g. names: [maize]")
    if isinstance(raw, dict):
        try:
            keys = sorted(int(k) for k in raw)
        except (TypeError, ValueError):
            raise ConfigError("class ids must be integers", path=path, field="names") from None
        if keys != list(range(len(keys))):
            raise ConfigError(f"class ids must be 0..{len(keys) - 1}, got {keys}", path=path, field="names")
        names = tuple(str(raw[k] if k in raw else raw[str(k)]) for k in keys)
    elif isinstance(raw, list):
        names = tuple(str(n) for n in raw)
    else:
        raise ConfigError(f"expected a list or mapping, got {type(raw).__name__}", path=path, field="names")
    nc = data.get("nc")
    if nc is not None and int(nc) != len(names):
        raise ConfigError(f"nc is {nc} but {len(names)} names are given", path=path, field="nc")
    return names


def _list_split(entry: str | Sequence[str], root: Path, yaml_path: Path, split: str, is_image) -> list[Path]:
    entries = [entry] if isinstance(entry, str) else list(entry)
    images: list[Path] = []
    for item in entries:
        target = Path(item) if Path(item).is_absolute() else root / item
        if target.is_dir():
            images += [p for p in target.rglob("*") if p.is_file() and is_image(p)]
        elif target.suffix == ".txt" and target.is_file():
            for line in target.read_text(encoding="utf-8").splitlines():
                line = line.strip()
                if not line:
                    continue
                base = target.parent if line.startswith("./") else root
                p = Path(line)
                images.append(p if p.is_absolute() else (base / p).resolve())
        else:
            raise ConfigError(f"{target} is neither a folder nor a .txt image list", path=yaml_path, field=split)
    return images


def write_dataset_yaml(path: str | Path, *, names: Sequence[str], splits: Mapping[str, str],
                       root: str = ".", counts: Mapping[str, Mapping[str, int]] | None = None,
                       comment: str = "") -> None:
    """Write the dataset YAML atomically; ``splits`` maps split name → folder or list, relative to ``root``."""
    data: dict = {"path": root}
    data.update({split: entry for split, entry in splits.items()})
    data["nc"] = len(names)
    data["names"] = list(names)
    if counts is not None:
        data["counts"] = {split: dict(c) for split, c in counts.items()}
    header = "".join(f"# {line}\n" for line in comment.splitlines())
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
