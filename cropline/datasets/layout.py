"""The dataset YAML that ``cropline train`` / ``val`` read: the YOLOv5/ultralytics layout.

.. code-block:: yaml

    path: .                 # dataset root (see below)
    train: images/train     # a folder of images (searched recursively), a .txt list of images, or a list of either
    val: images/val
    test: images/test       # optional
    nc: 1
    names: [maize]          # or {0: maize}
    counts: {train: {images: 2520, boxes: 31000}, ...}   # informational, written by `cropline dataset split`
    image_kind: frames      # optional: "frames" or "tiles" (see below)

The root is resolved as Ultralytics resolves it: no ``path`` (or ``path: .``, what cropline writes) is the YAML's
folder; another relative ``path`` is looked up under the working directory first, then beside the YAML. A split
entry that does not exist and starts with ``../`` is also tried without it, so a Roboflow export's ``data.yaml``
(``train: ../train/images`` beside ``train/``, ``valid/``) reads where it lies. Other keys with a string value
name extra splits (e.g. ``holdout``) when that folder or list exists.

``image_kind`` says how the images relate to what the model will be shown: ``frames`` — each image is a whole
camera frame resized to the training size (``cropline synth forward-dataset``), so a larger frame is resized
too, never tiled; ``tiles`` — crops cut at the camera's native scale (drone tiles), so a larger image is cut
into tiles like them. Absent: unknown (``predict``/``val`` then tile an image much larger than the training
images). The trainer records it in the checkpoint (:func:`cropline.models.checkpoint.training_image_kind`).

Labels are found per image with :func:`cropline.datasets.formats.label_path_for_image` (last ``images`` folder →
``labels``, suffix → ``.txt``). In a ``.txt`` list, a line starting with ``./`` is relative to the list's
folder (ultralytics' rule); any other relative line is relative to the dataset root.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from cropline.errors import ConfigError
from cropline.fileio import atomic_open, read_text

#: The split names, in the order they are written and reported.
SPLITS: tuple[str, ...] = ("train", "val", "test")
#: The values of a dataset YAML's ``image_kind`` (see the module docstring).
IMAGE_KINDS: tuple[str, ...] = ("frames", "tiles")


@dataclass(frozen=True)
class DatasetSpec:
    """A dataset as the trainer sees it.

    Attributes:
        root: absolute dataset root.
        splits: split name → absolute image paths, sorted; a split absent from the YAML maps to ``()``.
        names: class names, index = class id.
        counts: the informational ``counts`` block, ``{}`` when absent.
        yaml_path: the file this was read from.
        image_kind: ``"frames"``, ``"tiles"`` or ``None`` (not stated), see the module docstring.
    """

    root: Path
    splits: Mapping[str, tuple[Path, ...]]
    names: tuple[str, ...]
    counts: Mapping[str, Mapping[str, int]] = field(default_factory=dict)
    yaml_path: Path | None = None
    image_kind: str | None = None

    @property
    def nc(self) -> int:
        return len(self.names)

    def images(self, split: str) -> tuple[Path, ...]:
        if split not in self.splits:
            raise ConfigError(f"no split {split!r}; the dataset has {sorted(self.splits)}", path=self.yaml_path)
        return self.splits[split]

    def require_images(self, split: str) -> tuple[Path, ...]:
        """:meth:`images`, refusing a split that lists none (ConfigError naming the YAML and the split)."""
        images = self.images(split)
        if not images:
            raise ConfigError(f"the {split} split lists no images", path=self.yaml_path, field=split,
                              hint="check the folder or list it names")
        return images


def load_dataset_yaml(path: str | Path) -> DatasetSpec:
    """Read a dataset YAML and list the images of each split (see the module docstring for the layout)."""
    from cropline.datasets.images import is_image

    path = Path(path)
    if path.is_dir():
        raise ConfigError("is a folder; expected a dataset YAML (path/train/val/names)", path=path)
    text = read_text(path, "YAML", name="dataset YAML", error=ConfigError)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        raise ConfigError(f"not valid YAML: {getattr(exc, 'problem', exc)}", path=path,
                          line=None if line is None else line + 1) from None
    if not isinstance(data, dict):
        raise ConfigError("expected a mapping with path/train/val/names", path=path)
    root = _dataset_root(data.get("path"), path)
    names = _names(data, path)
    if data.get("train") in (None, ""):
        raise ConfigError("missing key", path=path, field="train", hint="e.g. train: images/train")
    splits: dict[str, tuple[Path, ...]] = {}
    for split in SPLITS:
        entry = data.get(split)
        splits[split] = () if entry in (None, "") else tuple(sorted(_list_split(entry, root, path, split, is_image)))
    for key, entry in data.items():  # extra splits (e.g. 'holdout') are kept too, when they exist
        if (key not in splits and key not in _NOT_SPLITS and isinstance(entry, str) and entry
                and _split_target(entry, root).exists()):
            splits[str(key)] = tuple(sorted(_list_split(entry, root, path, str(key), is_image)))
    counts = data.get("counts") or {}
    if not isinstance(counts, dict):
        raise ConfigError(f"expected a mapping split → counts, got {type(counts).__name__}", path=path, field="counts")
    kind = data.get("image_kind")
    if kind is not None and kind not in IMAGE_KINDS:
        raise ConfigError(f"expected one of {', '.join(IMAGE_KINDS)}, got {kind!r}", path=path, field="image_kind")
    return DatasetSpec(root=root, splits=splits, names=names, counts=counts, yaml_path=path.resolve(),
                       image_kind=kind)


#: Top-level keys of dataset YAMLs (cropline's, Ultralytics', Roboflow's) that never name a split.
_NOT_SPLITS = frozenset({"path", "nc", "names", "counts", "download", "yaml_file", "license", "url", "roboflow",
                         "channels", "kpt_shape", "flip_idx", "author", "description", "version",
                         "image_kind"})


def _dataset_root(raw, yaml_path: Path) -> Path:
    """The dataset root, as Ultralytics resolves it (module docstring)."""
    here = yaml_path.parent
    if raw is None or (isinstance(raw, str) and raw.strip() in ("", ".", "./")):
        return here.resolve()
    if not isinstance(raw, str):
        raise ConfigError(f"expected a folder, got {raw!r}", path=yaml_path, field="path")
    root = Path(raw).expanduser()
    if root.is_absolute():
        if not root.is_dir():
            raise ConfigError(f"{root} is not a folder", path=yaml_path, field="path")
        return root
    for candidate in (Path.cwd() / root, here / root):
        if candidate.is_dir():
            return candidate.resolve()
    raise ConfigError(f"{raw!r} is a folder neither under the working directory ({Path.cwd()}) nor beside the "
                      f"YAML ({here})", path=yaml_path, field="path")


def _split_target(item: str, root: Path) -> Path:
    """Where a split entry points; Ultralytics' rule for Roboflow exports: ``../x`` that is missing tries ``x``."""
    target = Path(item).expanduser()
    if target.is_absolute():
        return target
    full = root / target
    if not full.exists() and item.startswith("../"):
        alt = root / item[3:]
        if alt.exists():
            return alt.resolve()
    return full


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
    if not names:
        raise ConfigError("is empty; a dataset needs at least one class name", path=path, field="names",
                          hint="e.g. names: [maize]")
    items = raw.values() if isinstance(raw, dict) else raw
    for i, n in enumerate(items):
        if isinstance(n, dict | list | tuple | bool) or n is None or str(n).strip() == "":
            raise ConfigError(f"class {i} has no usable name ({n!r})", path=path, field="names")
    nc = data.get("nc")
    if nc is not None:
        if isinstance(nc, bool) or not isinstance(nc, int | float) or not math.isfinite(nc) or nc != int(nc):
            raise ConfigError(f"expected an integer, got {nc!r}", path=path, field="nc")
        if int(nc) != len(names):
            raise ConfigError(f"nc is {nc} but {len(names)} names are given", path=path, field="nc")
    return names


def _list_split(entry: str | Sequence[str], root: Path, yaml_path: Path, split: str, is_image) -> list[Path]:
    if not isinstance(entry, str | list | tuple):
        raise ConfigError(f"expected a folder, a .txt image list or a list of them, got {entry!r}", path=yaml_path,
                          field=split)
    entries = [entry] if isinstance(entry, str) else list(entry)
    images: list[Path] = []
    for item in entries:
        if not isinstance(item, str) or not item:
            raise ConfigError(f"expected a folder or a .txt image list, got {item!r}", path=yaml_path, field=split)
        target = _split_target(item, root)
        if target.is_dir():
            images += [p for p in target.rglob("*") if p.is_file() and is_image(p)]
        elif target.suffix == ".txt" and target.is_file():
            try:
                listing = target.read_text(encoding="utf-8")
            except UnicodeDecodeError:
                raise ConfigError(f"image list {target} is not a text file", path=yaml_path, field=split) from None
            for line in listing.splitlines():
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
                       comment: str = "", image_kind: str | None = None) -> None:
    """Write the dataset YAML atomically; ``splits`` maps split name → folder or list, relative to ``root``;
    ``image_kind`` (``frames``/``tiles``) when known."""
    if image_kind is not None and image_kind not in IMAGE_KINDS:
        raise ValueError(f"image_kind must be one of {IMAGE_KINDS}, got {image_kind!r}")
    data: dict = {"path": root}
    data.update({split: entry for split, entry in splits.items()})
    data["nc"] = len(names)
    data["names"] = list(names)
    if image_kind is not None:
        data["image_kind"] = image_kind
    if counts is not None:
        data["counts"] = {split: dict(c) for split, c in counts.items()}
    header = "".join(f"# {line}\n" for line in comment.splitlines())
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
