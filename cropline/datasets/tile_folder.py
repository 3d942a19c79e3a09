"""Tiling a whole labelled folder: the paper's 400 photos → 3,600 tiles, with a manifest to trace every tile.

Output layout (``out/``)::

    images/<sub>/<stem>__r<row>c<col>.<ext>   tiles (sub-folders of the source's images/ are kept)
    labels/<sub>/<stem>__r<row>c<col>.txt     YOLO labels in tile coordinates (empty file: no boxes)
    annotations/…xml                          LabelImg VOC copies, with ``write_voc``
    points/…txt                               tile-level plant points, when the source had point labels
    tiles.csv                                 tile, source, row, col, x0_px, y0_px, width_px, height_px, boxes, clipped_boxes
    counts.csv                                per source image: size, tiles, boxes, points, boxes_estimated, split
    classes.txt                               class names, one a line

Bad source files are reported (file and line) and skipped; the run goes on with the good ones.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cropline.datasets.formats import boxes_to_yolo, write_points, write_voc_xml, write_yolo_labels
from cropline.datasets.images import read_image_bgr, write_image
from cropline.datasets.issues import Issue, count_errors, make_issue
from cropline.datasets.point_boxes import PointBoxRule
from cropline.datasets.sources import (
    detect_label_format,
    find_images,
    image_root,
    read_labels_for_image,
    resolve_names,
)
from cropline.datasets.tiling import TileGrid, boxes_in_tile, points_in_tile, tile_name
from cropline.errors import ConfigError, InputError
from cropline.fileio import atomic_dir, atomic_open

TILES_CSV = "tiles.csv"
COUNTS_CSV = "counts.csv"
COUNTS_FIELDS = ("source", "split", "width_px", "height_px", "tiles", "boxes", "points", "boxes_estimated")
TILES_FIELDS = ("tile", "source", "row", "col", "x0_px", "y0_px", "width_px", "height_px", "boxes",
                "clipped_boxes")


@dataclass(frozen=True)
class TilingReport:
    """What a tiling run did.

    Attributes:
        sources: source images tiled (bad ones excluded).
        tiles: tiles written.
        source_boxes: boxes in the source images.
        tile_boxes: box pieces written to tiles (a box cut by a tile border counts once per tile kept).
        clipped_boxes: of those, pieces cut by a tile border (visible fraction < 1).
        dropped_pieces: pieces cut off with less than ``min_visible`` of their box inside the tile.
        lost_boxes: source boxes kept in no tile at all (0 without overlap when ``min_visible ≤ 0.25``).
        clipped_fractions: shape ``(clipped_boxes,)`` visible fraction of each kept clipped piece.
        skipped_images: source images that could not be read.
        issues: every problem found, with file and line.
    """

    sources: int
    tiles: int
    source_boxes: int
    tile_boxes: int
    clipped_boxes: int
    dropped_pieces: int
    lost_boxes: int
    clipped_fractions: np.ndarray
    skipped_images: int
    issues: tuple[Issue, ...] = field(default=())

    @property
    def errors(self) -> int:
        return count_errors(self.issues)

    def summary(self) -> str:
        fr = self.clipped_fractions
        clipped = (f"{self.clipped_boxes} pieces clipped at tile borders (visible fraction min {fr.min():.2f}, "
                   f"median {np.median(fr):.2f})" if len(fr) else "no box clipped at a tile border")
        return "\n".join([
            f"{self.sources} source images → {self.tiles} tiles ({self.skipped_images} images skipped)",
            f"{self.source_boxes} source boxes → {self.tile_boxes} tile boxes; {clipped}; "
            f"{self.dropped_pieces} slivers dropped below min_visible; "
            f"{self.lost_boxes} source boxes in no tile",
        ])


def tile_dataset(src: str | Path, out: str | Path, grid: TileGrid = TileGrid(), *,
                 label_format: str | None = None, names: Sequence[str] | None = None,
                 rule: PointBoxRule | None = None, write_voc: bool = False, force: bool = False,
                 progress: bool = True) -> TilingReport:
    """Tile every image of ``src`` with its labels into a new folder ``out`` (written atomically)."""
    with atomic_dir(out, force=force) as tmp:
        return tile_into(src, tmp, grid, label_format=label_format, names=names, rule=rule,
                         write_voc=write_voc, progress=progress)


def tile_into(src: str | Path, out_dir: Path, grid: TileGrid, *, label_format: str | None = None,
              names: Sequence[str] | None = None, rule: PointBoxRule | None = None, write_voc: bool = False,
              progress: bool = True) -> TilingReport:
    """:func:`tile_dataset` into an existing (empty) folder; for pipelines that manage atomicity themselves."""
    src = Path(src)
    images = find_images(src)
    if not images:
        raise InputError("no images found", path=image_root(src))
    label_format = label_format or detect_label_format(src)
    names, _ = resolve_names(src, names)
    rule = rule or PointBoxRule()
    root = image_root(src)
    issues: list[Issue] = []
    tile_rows: list[dict] = []
    count_rows: list[dict] = []
    totals = dict(source_boxes=0, tile_boxes=0, dropped=0, lost=0, skipped=0)
    fractions: list[np.ndarray] = []
    for image_path in tqdm(images, desc="tile", unit="img", disable=not progress):
        try:
            image = read_image_bgr(image_path)
        except InputError as exc:
            issues.append(make_issue("bad-image", exc.detail, image_path))
            totals["skipped"] += 1
            continue
        wh = (image.shape[1], image.shape[0])
        try:
            windows = grid.windows(wh)
        except ConfigError as exc:  # e.g. a 2-px image cannot be cut 3 ways: skip it, keep going
            issues.append(make_issue("too-small", f"{wh[0]}×{wh[1]} image: {exc.detail}", image_path))
            totals["skipped"] += 1
            continue
        labelled, found = read_labels_for_image(image_path, wh, label_format, names, rule, image)
        issues += found
        boxes = labelled.boxes
        rel = image_path.relative_to(root)
        kept_anywhere = np.zeros(len(boxes), dtype=bool)
        for t in range(len(windows)):
            name = tile_name(rel.stem, int(windows.row[t]), int(windows.col[t]))
            tile_rel = rel.parent / f"{name}{image_path.suffix}"
            crop = windows.crop(image, t)
            write_image(out_dir / "images" / tile_rel, crop, atomic=False)
            in_tile = boxes_in_tile(boxes, windows, t, grid.min_visible)
            kept_anywhere[in_tile.source_index] = True
            write_yolo_labels(out_dir / "labels" / tile_rel.with_suffix(".txt"), boxes_to_yolo(in_tile.boxes), atomic=False)
            if write_voc:
                write_voc_xml(out_dir / "annotations" / tile_rel.with_suffix(".xml"), in_tile.boxes, names,
                              image_path=out_dir / "images" / tile_rel, depth=crop.shape[2], atomic=False)
            if labelled.label_path is not None and label_format == "points":
                write_points(out_dir / "points" / tile_rel.with_suffix(".txt"),
                             points_in_tile(labelled.uv_px, windows, t), atomic=False)
            clipped = in_tile.visible_fraction < 1.0
            fractions.append(in_tile.visible_fraction[clipped])
            totals["tile_boxes"] += len(in_tile.boxes)
            totals["dropped"] += _slivers(boxes, windows, t, grid.min_visible)
            x0, y0, w, h = (int(v) for v in windows.xywh_px[t])
            tile_rows.append(dict(tile=tile_rel.as_posix(), source=rel.as_posix(), row=int(windows.row[t]),
                                  col=int(windows.col[t]), x0_px=x0, y0_px=y0, width_px=w, height_px=h,
                                  boxes=len(in_tile.boxes), clipped_boxes=int(clipped.sum())))
        totals["source_boxes"] += len(boxes)
        totals["lost"] += int((~kept_anywhere).sum())
        count_rows.append(dict(source=rel.as_posix(), split="", width_px=wh[0], height_px=wh[1],
                               tiles=len(windows), boxes=len(boxes), points=len(labelled.uv_px),
                               boxes_estimated=int(labelled.estimated.sum())))
    write_csv(out_dir / TILES_CSV, TILES_FIELDS, tile_rows)
    write_csv(out_dir / COUNTS_CSV, COUNTS_FIELDS, count_rows)
    with atomic_open(out_dir / "classes.txt", "w", encoding="utf-8") as fh:
        fh.write("".join(f"{n}\n" for n in names))
    all_fractions = np.concatenate(fractions) if fractions else np.zeros(0)
    return TilingReport(sources=len(count_rows), tiles=len(tile_rows), source_boxes=totals["source_boxes"],
                        tile_boxes=totals["tile_boxes"], clipped_boxes=len(all_fractions),
                        dropped_pieces=totals["dropped"], lost_boxes=totals["lost"],
                        clipped_fractions=all_fractions, skipped_images=totals["skipped"], issues=tuple(issues))


def _slivers(boxes, windows, index: int, min_visible: float) -> int:
    """Pieces of boxes that touch tile ``index`` with positive area but less than ``min_visible``."""
    touching = boxes_in_tile(boxes, windows, index, min_visible=1e-12)
    return int((touching.visible_fraction < min_visible).sum())


def write_csv(path: Path, fieldnames: Sequence[str], rows: Sequence[dict]) -> None:
    with atomic_open(path, "w", encoding="utf-8", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(fieldnames))
        writer.writeheader()
        writer.writerows(rows)


def read_csv(path: Path, required: tuple[str, ...] = ()) -> list[dict[str, str]]:
    """Rows of a ``tiles.csv`` / ``counts.csv``; InputError naming the file (and line, column) when unreadable."""
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            fields = [f.strip() for f in reader.fieldnames or []]
    except UnicodeDecodeError:
        raise InputError("not a text CSV file (binary content)", path=path) from None
    except csv.Error as exc:
        raise InputError(f"cannot read it as CSV: {exc}", path=path) from None
    for name in required:
        if name not in fields:
            raise InputError(f"no column {name!r} (columns: {', '.join(fields) or 'none'})", path=path, line=1,
                             field=name)
    for i, row in enumerate(rows, start=2):
        for name in required:
            if not (row.get(name) or "").strip():
                raise InputError("empty cell", path=path, line=i, field=name)
    return rows
