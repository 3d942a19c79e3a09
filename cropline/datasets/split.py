"""Seeded, reproducible train/val/test split, grouped by source photo so that no photo leaks across splits.

The paper split its 3,600 tiles 7:2:1 without saying how. Splitting tiles at random puts neighbouring tiles
of one photo (same light, same plants cut in two at the border) into train and test, which inflates test
scores; the default here keeps all tiles of a source photo together (``group=True``); ``group=False`` is the
paper's plain split over tiles.

Assignment: groups are shuffled with ``numpy.random.default_rng(seed)`` (over their sorted names, so the result
does not depend on file-system order); optionally ordered by box-count stratum; then each group goes to the
split furthest below its target share of *images* so far. Sizes therefore match the ratios to within one group
(exactly 2,520 / 720 / 360 for 400 photos × 9 tiles), and with stratification every box-count stratum is
spread over the splits in the same proportions.
"""

from __future__ import annotations

import shutil
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cropline.datasets.formats import label_path_for_image, parse_yolo_labels
from cropline.datasets.images import list_images
from cropline.datasets.layout import SPLITS, write_dataset_yaml
from cropline.datasets.sources import resolve_names
from cropline.datasets.tile_folder import (
    COUNTS_CSV,
    COUNTS_FIELDS,
    TILES_CSV,
    TILES_FIELDS,
    read_csv,
    write_csv,
)
from cropline.datasets.tiling import parse_tile_name
from cropline.errors import ConfigError, InputError
from cropline.fileio import atomic_dir

DATASET_YAML = "dataset.yaml"
SPLIT_CSV = "split.csv"
MODES = ("copy", "link", "move")
#: Folders beside ``images/`` that are split along with it when present (same relative layout).
COMPANION_FOLDERS: tuple[tuple[str, str], ...] = (("labels", ".txt"), ("points", ".txt"), ("annotations", ".xml"))


def parse_ratios(text: str | Sequence[float]) -> tuple[float, float, float]:
    """``"7:2:1"``, ``"0.7,0.2,0.1"`` or a sequence → fractions for (train, val, test) that sum to 1."""
    if isinstance(text, str):
        parts = text.replace(",", ":").split(":")
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise ConfigError(f"expected numbers like 7:2:1, got {text!r}", field="ratios") from None
    else:
        values = [float(v) for v in text]
    if len(values) == 2:
        values.append(0.0)
    if len(values) != 3 or any(v < 0 for v in values) or sum(values) <= 0:
        raise ConfigError(f"expected three non-negative ratios train:val:test, got {text!r}", field="ratios")
    total = sum(values)
    return values[0] / total, values[1] / total, values[2] / total


def assign_splits(group_names: Sequence[str], group_sizes: Sequence[int], ratios: Sequence[float], seed: int,
                  strata: Sequence[int] | None = None) -> np.ndarray:
    """Split index (0 train, 1 val, 2 test) per group; see the module docstring for the rule.

    Args:
        group_names: unique group names; they fix the order before shuffling.
        group_sizes: images per group (what the ratios apply to).
        ratios: target fractions per split, summing to 1.
        seed: shuffling seed.
        strata: optional stratum per group (e.g. box-count bin); each stratum is spread over the splits.
    """
    n = len(group_names)
    sizes = np.asarray(group_sizes, dtype=np.float64)
    if sizes.shape != (n,):
        raise ValueError(f"{n} group names but {sizes.shape} sizes")
    by_name = np.argsort(np.asarray(group_names, dtype=object), kind="stable")
    order = by_name[np.random.default_rng(seed).permutation(n)]
    if strata is not None:
        strata_arr = np.asarray(strata)
        order = order[np.argsort(strata_arr[order], kind="stable")]
    target = np.asarray(ratios, dtype=np.float64)
    assigned = np.zeros(len(target))
    split = np.zeros(n, dtype=np.int64)
    for g in order:
        deficit = target * (assigned.sum() + sizes[g]) - assigned
        k = int(np.argmax(deficit))
        split[g] = k
        assigned[k] += sizes[g]
    return split


def box_count_strata(box_counts: Sequence[int], n_strata: int) -> np.ndarray:
    """Quantile bin of each group's box count, ``(n,)`` int in ``[0, n_strata)``."""
    counts = np.asarray(box_counts, dtype=np.float64)
    if n_strata < 2 or len(counts) == 0:
        return np.zeros(len(counts), dtype=np.int64)
    edges = np.quantile(counts, np.linspace(0, 1, n_strata + 1)[1:-1])
    return np.searchsorted(edges, counts, side="right").astype(np.int64)


@dataclass(frozen=True)
class SplitReport:
    """What a split run wrote.

    Attributes:
        counts: split → ``{"images", "boxes", "groups"}``.
        shared_groups: groups with images in more than one split (0 in grouped mode, by construction).
        grouped: whether images were grouped by source.
        seed, ratios: as used.
        yaml_path: the dataset YAML written.
    """

    counts: Mapping[str, Mapping[str, int]]
    shared_groups: int
    grouped: bool
    seed: int
    ratios: tuple[float, float, float]
    yaml_path: Path

    def summary(self) -> str:
        lines = [f"{'split':<6} {'images':>7} {'boxes':>8} {'sources':>8}"]
        for split in SPLITS:
            c = self.counts[split]
            lines.append(f"{split:<6} {c['images']:>7} {c['boxes']:>8} {c['groups']:>8}")
        mode = "grouped by source" if self.grouped else "NOT grouped (plain split over images)"
        lines.append(f"{mode}; sources shared between splits: {self.shared_groups}; seed {self.seed}")
        return "\n".join(lines)


def split_dataset(src: str | Path, out: str | Path, *, ratios: Sequence[float] | str = (7, 2, 1), seed: int = 0,
                  group: bool = True, stratify: bool = False, n_strata: int = 4,
                  names: Sequence[str] | None = None, mode: str = "copy", force: bool = False,
                  progress: bool = True, yaml_comment: str = "") -> SplitReport:
    """Split the images of ``src`` (``images/`` + ``labels/``, e.g. from ``tile_dataset``) into a new folder.

    ``out`` gets ``images/{train,val,test}/``, the same for ``labels/`` (and ``points/``, ``annotations/``
    when present) — every one of them, empty when its ratio gives it no images (ratios that leave *train* empty
    are refused), ``split.csv`` (image, group, split, boxes), ``dataset.yaml``, and ``counts.csv`` /
    ``tiles.csv`` with a split column when ``src`` has them. ``mode``: ``copy``, ``link`` (hard links, copies
    where linking fails) or ``move`` (for pipelines that built ``src`` themselves).
    """
    with atomic_dir(out, force=force) as tmp:
        report = split_into(src, tmp, ratios=ratios, seed=seed, group=group, stratify=stratify, n_strata=n_strata,
                            names=names, mode=mode, progress=progress, yaml_comment=yaml_comment)
    return SplitReport(report.counts, report.shared_groups, report.grouped, report.seed, report.ratios,
                       Path(out) / DATASET_YAML)


def split_into(src: str | Path, out_dir: Path, *, ratios: Sequence[float] | str = (7, 2, 1), seed: int = 0,
               group: bool = True, stratify: bool = False, n_strata: int = 4,
               names: Sequence[str] | None = None, mode: str = "copy", progress: bool = True,
               yaml_comment: str = "") -> SplitReport:
    """:func:`split_dataset` into an existing (empty) folder."""
    if mode not in MODES:
        raise ConfigError(f"unknown mode {mode!r}; expected one of {list(MODES)}", field="mode")
    src = Path(src)
    image_dir = src / "images"
    if not image_dir.is_dir():
        raise InputError("has no images/ folder", path=src, hint="split expects images/ and labels/ (e.g. tile output)")
    fractions = parse_ratios(ratios)
    names, _ = resolve_names(src, names)
    images = list_images(image_dir)
    if not images:
        raise InputError("no images found", path=image_dir)
    rel_images = [p.relative_to(image_dir) for p in images]
    boxes = np.array([len(parse_yolo_labels(label_path_for_image(p), num_classes=len(names))[0]) for p in images])
    sources = _source_of(src, rel_images)
    groups = [s if group else r.as_posix() for s, r in zip(sources, rel_images, strict=True)]
    group_names = sorted(set(groups))
    index = {g: i for i, g in enumerate(group_names)}
    member = np.array([index[g] for g in groups])
    sizes = np.bincount(member, minlength=len(group_names))
    group_boxes = np.bincount(member, weights=boxes, minlength=len(group_names))
    strata = box_count_strata(group_boxes, n_strata) if stratify else None
    group_split = assign_splits(group_names, sizes, fractions, seed, strata)
    image_split = group_split[member]
    if not np.any(image_split == 0):
        raise ConfigError(f"ratios {':'.join(f'{r:g}' for r in fractions)} leave the train split without images "
                          f"({len(images)} image(s) in {len(group_names)} source group(s))", field="ratios",
                          hint="give train a share, e.g. 7:2:1")

    # every split the YAML names gets its folders, empty or not, so that the YAML always loads
    companions = [folder for folder, _ in COMPANION_FOLDERS if (src / folder).is_dir()]
    for split in SPLITS:
        for folder in ("images", "labels", *companions):
            (out_dir / folder / split).mkdir(parents=True, exist_ok=True)
    for rel, k in tqdm(list(zip(rel_images, image_split, strict=True)), desc="split", unit="img",
                       disable=not progress):
        split = SPLITS[k]
        _place(image_dir / rel, out_dir / "images" / split / rel, mode)
        for folder, suffix in COMPANION_FOLDERS:
            companion = (src / folder / rel).with_suffix(suffix)
            if companion.exists():
                _place(companion, (out_dir / folder / split / rel).with_suffix(suffix), mode)

    counts = {split: {"images": int((image_split == k).sum()), "boxes": int(boxes[image_split == k].sum()),
                      "groups": len(set(np.asarray(sources)[image_split == k]))}
              for k, split in enumerate(SPLITS)}
    splits_of_source: dict[str, set[int]] = defaultdict(set)
    for s, k in zip(sources, image_split, strict=True):
        splits_of_source[s].add(int(k))
    shared = sum(1 for ks in splits_of_source.values() if len(ks) > 1)

    write_csv(out_dir / SPLIT_CSV, ("image", "group", "split", "boxes"),
              [dict(image=f"{SPLITS[k]}/{r.as_posix()}", group=g, split=SPLITS[k], boxes=int(b))
               for r, g, k, b in zip(rel_images, groups, image_split, boxes, strict=True)])
    _carry_tables(src, out_dir, rel_images, image_split, sources)
    comment = (f"written by `cropline dataset split`: ratios {':'.join(f'{r:g}' for r in fractions)}, seed {seed}, "
               f"{'grouped by source photo' if group else 'not grouped'}{', stratified by box count' if stratify else ''}")
    if yaml_comment:
        comment += "\n" + yaml_comment
    yaml_counts = {split: {"images": c["images"], "boxes": c["boxes"], "sources": c["groups"]}
                   for split, c in counts.items()}
    # tiles.csv is the tiler's manifest: the images are native-scale tiles (predict/val slice larger images)
    write_dataset_yaml(out_dir / DATASET_YAML, names=names, counts=yaml_counts, comment=comment,
                       splits={split: f"images/{split}" for split in SPLITS},
                       image_kind="tiles" if (src / TILES_CSV).is_file() else None)
    return SplitReport(counts, shared, group, seed, fractions, out_dir / DATASET_YAML)


def _source_of(src: Path, rel_images: Sequence[Path]) -> list[str]:
    """The source photo of each image: from ``tiles.csv``, else from the tile name, else the image itself."""
    manifest: dict[str, str] = {}
    if (src / TILES_CSV).is_file():
        manifest = {row["tile"]: row["source"] for row in read_csv(src / TILES_CSV, ("tile", "source"))}
    sources = []
    for rel in rel_images:
        key = rel.as_posix()
        if key in manifest:
            sources.append(manifest[key])
            continue
        parsed = parse_tile_name(rel.stem)
        stem = parsed[0] if parsed else rel.stem
        sources.append((rel.parent / stem).as_posix())
    return sources


def _carry_tables(src: Path, out_dir: Path, rel_images: Sequence[Path], image_split: np.ndarray,
                  sources: Sequence[str]) -> None:
    split_of_image = {r.as_posix(): SPLITS[k] for r, k in zip(rel_images, image_split, strict=True)}
    if (src / TILES_CSV).is_file():
        rows = [dict(row, tile=f"{split_of_image[row['tile']]}/{row['tile']}")
                for row in read_csv(src / TILES_CSV, ("tile",)) if row["tile"] in split_of_image]
        write_csv(out_dir / TILES_CSV, TILES_FIELDS, rows)
    if (src / COUNTS_CSV).is_file():
        split_of_source: dict[str, str] = {}
        for s, k in zip(sources, image_split, strict=True):
            split_of_source.setdefault(s, SPLITS[k])  # grouped: one split per source
        rows = [dict(row, split=split_of_source.get(row["source"], ""))
                for row in read_csv(src / COUNTS_CSV, ("source",))]
        write_csv(out_dir / COUNTS_CSV, COUNTS_FIELDS, rows)
    if (src / "classes.txt").is_file():
        shutil.copy2(src / "classes.txt", out_dir / "classes.txt")


def _place(source: Path, target: Path, mode: str) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    if mode == "move":
        source.replace(target)
        return
    if mode == "link":
        try:
            target.hardlink_to(source)
            return
        except OSError:
            pass
    shutil.copy2(source, target)
