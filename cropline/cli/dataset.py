"""``cropline dataset``: tile, split, check, convert and build detector datasets.

Each command parses its options, calls one library function in :mod:`cropline.datasets`, and prints. Problems
in individual files are printed one a line (``file:line: error: …``) and skipped; the command then exits with
status 2 so that scripts notice, after finishing the good files.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import click

from cropline.cli.types import Count, Grid, Number, Ratios
from cropline.datasets.issues import ERROR, Issue


def _names(_ctx, _param, value: str | None) -> tuple[str, ...] | None:
    return tuple(n.strip() for n in value.split(",") if n.strip()) if value else None


force_option = click.option("--force", is_flag=True, help="Replace an existing output.")
progress_option = click.option("--progress/--no-progress", default=True, show_default=True,
                               help="Show a progress bar.")
names_option = click.option("--names", callback=_names, metavar="A,B",
                            help="Class names in id order (default: classes.txt, else 'maize').")
labels_option = click.option("--labels", "label_format", type=click.Choice(["yolo", "voc", "points"]),
                             help="Label format of the source (default: detected from its folders).")


def report_issues(issues: Sequence[Issue], *, max_lines: int = 200) -> int:
    """Print issues to stderr, one a line; return the number of errors."""
    errors = sum(1 for issue in issues if issue.severity == ERROR)
    for issue in list(issues)[:max_lines]:
        click.echo(str(issue), err=True)
    if len(issues) > max_lines:
        click.echo(f"... and {len(issues) - max_lines} more issues", err=True)
    if issues:
        click.echo(f"{errors} errors, {len(issues) - errors} warnings", err=True)
    return errors


def exit_for(errors: int) -> None:
    if errors:
        sys.exit(2)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def dataset() -> None:
    """Build, check and convert detector datasets (YOLO txt / LabelImg VOC).

    \b
    Example:
      cropline synth drone --out drone/ -n 400 --seed 0
      cropline dataset tile drone/ --out tiles/ --grid 3x3
      cropline dataset split tiles/ --out ds/ --ratios 7:2:1 --seed 0
      cropline dataset check ds/dataset.yaml
    """


@dataset.command()
@click.argument("src", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), help="New folder for the tiles.")
@click.option("--grid", default="3x3", show_default=True, type=Grid(1, 100, metavar="ROWSxCOLS"), help="ROWSxCOLS.")
@click.option("--overlap-px", default=0, show_default=True, type=Count(0, 100_000),
              help="Overlap between neighbouring tiles, pixels.")
@click.option("--overlap-fraction", default=0.0, show_default=True, type=click.FloatRange(0, 1, max_open=True),
              help="Overlap as a fraction of the tile size (instead of --overlap-px).")
@click.option("--min-visible", default=0.25, show_default=True, type=click.FloatRange(0, 1, min_open=True),
              help="Keep a clipped box when at least this fraction of its area is in the tile.")
@labels_option
@names_option
@click.option("--voc", "write_voc", is_flag=True, help="Also write LabelImg VOC XML per tile.")
@force_option
@progress_option
def tile(src: Path, out: Path, grid, overlap_px, overlap_fraction, min_visible, label_format, names, write_voc,
         force, progress) -> None:
    """Cut every image (and its boxes) into a ROWSxCOLS grid of tiles.

    \b
    Example:
      cropline dataset tile drone/ --out tiles/ --grid 3x3 --overlap-px 32
    """
    from cropline.datasets.tile_folder import tile_dataset
    from cropline.datasets.tiling import TileGrid

    tiles = TileGrid(rows=grid[0], cols=grid[1], overlap_px=overlap_px, overlap_fraction=overlap_fraction,
                     min_visible=min_visible)
    report = tile_dataset(src, out, tiles, label_format=label_format, names=names, write_voc=write_voc,
                          force=force, progress=progress)
    errors = report_issues(report.issues)
    click.echo(report.summary())
    click.echo(f"wrote {out}")
    exit_for(errors)


@dataset.command()
@click.argument("src", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), help="New folder for the split dataset.")
@click.option("--ratios", type=Ratios(), default="7:2:1", show_default=True, help="train:val:test.")
@click.option("--seed", default=0, show_default=True, type=Count(0, 2**31))
@click.option("--group/--no-group", default=True, show_default=True,
              help="Keep all tiles of a source photo in one split; --no-group is the paper's plain split.")
@click.option("--stratify", is_flag=True, help="Spread box-count quartiles evenly over the splits.")
@click.option("--mode", type=click.Choice(["copy", "link"]), default="copy", show_default=True,
              help="Copy files or hard-link them.")
@names_option
@force_option
@progress_option
def split(src: Path, out: Path, ratios, seed, group, stratify, mode, names, force, progress) -> None:
    """Split images/ + labels/ into train/val/test and write dataset.yaml.

    \b
    Example:
      cropline dataset split tiles/ --out ds/ --ratios 7:2:1 --seed 0 --stratify
    """
    from cropline.datasets.split import split_dataset

    report = split_dataset(src, out, ratios=ratios, seed=seed, group=group, stratify=stratify, names=names,
                           mode=mode, force=force, progress=progress)
    click.echo(report.summary())
    click.echo(f"wrote {report.yaml_path}")


@dataset.command()
@click.argument("recipe", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.argument("src", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), help="New folder for the dataset.")
@force_option
@progress_option
def build(recipe: Path, src: Path, out: Path, force, progress) -> None:
    """Build a dataset from SRC by a recipe YAML (labels → tiles → split → dataset.yaml).

    \b
    Example:
      cropline synth drone --out drone/ -n 400 --seed 0
      cropline dataset build datasets/maize_paper.yaml drone/ --out runs/datasets/paper
    """
    from cropline.datasets.recipe import Recipe, build_dataset

    report = build_dataset(Recipe.from_yaml(recipe), src, out, force=force, progress=progress)
    errors = report_issues(report.tiling.issues)
    click.echo(report.summary())
    exit_for(errors)


@dataset.command("build-maize-uav")
@click.option("--src", default="../shared/data/maize_uav", show_default=True,
              type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="The maize_uav folder (images/, points/); the default is relative to the repository root.")
@click.option("--out", default="runs/datasets/maize_uav", show_default=True, type=click.Path(path_type=Path),
              help="New folder for the dataset (runs/ is git-ignored).")
@click.option("--recipe", "recipe_path", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Recipe YAML (default: the built-in maize_uav recipe = datasets/maize_uav/recipe.yaml).")
@force_option
@progress_option
def build_maize_uav(src: Path, out: Path, recipe_path: Path | None, force, progress) -> None:
    """Build the maize_uav detector dataset: points → ExG boxes → 1×4 tiles → 7:2:1 split by plot.

    Per-plot plant counts (for count MAE) go to counts.csv, tile-level points to points/.

    \b
    Example:
      cropline dataset build-maize-uav --out runs/datasets/maize_uav --force
    """
    from cropline.datasets.recipe import Recipe, build_dataset, maize_uav_recipe

    recipe = Recipe.from_yaml(recipe_path) if recipe_path else maize_uav_recipe()
    report = build_dataset(recipe, src, out, force=force, progress=progress)
    errors = report_issues(report.tiling.issues)
    click.echo(report.summary())
    exit_for(errors)


@dataset.command("build-eye")
@click.option("--src", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="The folder the label files mirror (frames/*.jpg and the video) [default: ../shared/data/"
                   "maize_video under the working directory, else beside the repository checkout].")
@click.option("--labels", "labels_dir", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Folder of eye-label files [default: the shipped datasets/maize_video_eye].")
@click.option("--out", default="runs/datasets/maize_video_eye", show_default=True, type=click.Path(path_type=Path),
              help="New folder for the dataset.")
@force_option
@progress_option
def build_eye(src: Path | None, labels_dir: Path | None, out: Path, force, progress) -> None:
    """Build a detector dataset from plants boxed by eye on real forward frames.

    Each rough box is snapped to the vegetation inside it and each frame is cut below its last fully labelled
    row; training frames also give their two halves. The label format is in cropline.datasets.eye_labels.

    \b
    Example:
      cropline dataset build-eye --out runs/datasets/maize_video_eye
      cropline val --weights forward --data runs/datasets/maize_video_eye/dataset.yaml --split test
    """
    from cropline.datasets.eye_labels import build_eye_labelled
    from cropline.errors import InputError
    from cropline.resources import CHECKOUT, PACKAGE_DATA

    if src is None:
        tried = [Path("../shared/data/maize_video"), CHECKOUT.parent / "shared" / "data" / "maize_video"]
        src = next((p for p in tried if p.is_dir()), None)
        if src is None:
            raise InputError("no --src given and no maize_video folder at " + " or ".join(map(str, tried)),
                             field="--src", hint="pass the folder that holds frames/ and the video")
    report = build_eye_labelled(src, labels_dir or PACKAGE_DATA / "datasets" / "maize_video_eye", out, force=force,
                                progress=progress)
    click.echo(report.summary())


@dataset.command()
@click.argument("data", type=click.Path(exists=True, path_type=Path))
@labels_option
@names_option
@click.option("--duplicate-iou", default=0.9, show_default=True, type=click.FloatRange(0, 1, min_open=True),
              help="Same-class boxes of one image with at least this IoU are reported as duplicates.")
@click.option("--strict", is_flag=True, help="Exit 2 on warnings too (e.g. images without a label file).")
@progress_option
def check(data: Path, label_format, names, duplicate_iou, strict, progress) -> None:
    """Check a dataset folder or dataset YAML: bad images and label lines, duplicates, orphans.

    Every problem is printed as FILE:LINE: severity: message [kind]; the exit status is 2 when there are
    errors (or warnings, with --strict), 0 when the dataset is clean.

    \b
    Example:
      cropline dataset check runs/datasets/maize_uav/dataset.yaml
      cropline dataset check labelimg_folder/ --labels voc --names maize,weed
    """
    from cropline.datasets.check import check_dataset
    from cropline.datasets.stats import summary_table

    scan = check_dataset(data, label_format=label_format, names=names, duplicate_iou=duplicate_iou,
                         progress=progress)
    report_issues(scan.issues, max_lines=10_000)
    click.echo(summary_table(scan))
    exit_for(scan.errors + (scan.warnings if strict else 0))


@dataset.command()
@click.argument("data", type=click.Path(exists=True, path_type=Path))
@click.option("--out", "png", type=click.Path(dir_okay=False, path_type=Path),
              help="PNG for the histograms (default: DATA's folder / stats.png).")
@labels_option
@names_option
@click.option("--force", is_flag=True, help="Replace an existing PNG.")
@progress_option
def stats(data: Path, png: Path | None, label_format, names, force, progress) -> None:
    """Summary table per split and a PNG of box-size and boxes-per-image histograms.

    \b
    Example:
      cropline dataset stats runs/datasets/maize_uav/dataset.yaml --out maize_uav_stats.png
    """
    from cropline.datasets.check import check_dataset
    from cropline.datasets.stats import plot_stats, summary_table
    from cropline.fileio import check_writable

    png = png or ((data.parent if data.is_file() else data) / "stats.png")
    check_writable(png, force=force)
    scan = check_dataset(data, label_format=label_format, names=names, progress=progress)
    click.echo(summary_table(scan))
    click.echo(f"wrote {plot_stats(scan, png, title=str(data))}")


@dataset.command()
@click.argument("src", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), help="New dataset folder.")
@click.option("--to", "target", type=click.Choice(["yolo", "voc", "both", "coco"]), required=True,
              help="Label format(s) to write (coco: one annotations.json).")
@click.option("--from", "from_format", type=click.Choice(["yolo", "voc", "coco"]),
              help="Source label format (default: detected; coco: annotations.json, _annotations.coco.json, "
                   "instances*.json).")
@names_option
@force_option
@progress_option
def convert(src: Path, out: Path, target, from_format, names, force, progress) -> None:
    """Convert labels between YOLO txt, LabelImg VOC XML and COCO JSON (images are linked or copied).

    \b
    Example:
      cropline dataset convert labelimg_folder/ --to yolo --out yolo_folder/ --names maize
      cropline dataset convert yolo_folder/ --to coco --out coco_folder/
      cropline dataset convert roboflow_export/train --from coco --to yolo --out yolo_train/
    """
    from cropline.datasets.convert import convert_dataset

    report = convert_dataset(src, out, to=target, from_format=from_format, names=names, force=force,
                             progress=progress)
    errors = report_issues(report.issues)
    click.echo(report.summary())
    click.echo(f"wrote {out}")
    exit_for(errors)


@dataset.command("points-to-boxes")
@click.argument("src", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), help="New dataset folder.")
@click.option("--rule", "method", type=click.Choice(["exg", "fixed-px", "fixed-mm"]), default="exg",
              show_default=True, help="exg: the plant's vegetation extent; fixed-px / fixed-mm: a square.")
@click.option("--size-px", default=32.0, show_default=True, type=Number(0, 10_000, min_open=True, unit="px"),
              help="Square side for fixed-px (and the exg fallback).")
@click.option("--size-mm", default=100.0, show_default=True, type=Number(0, 10_000, min_open=True, unit="mm"),
              help="Square side on the ground for fixed-mm.")
@click.option("--gsd-mm-per-px", type=Number(0, 1000, min_open=True),
              help="Ground sampling distance for fixed-mm.")
@click.option("--search-radius-px", default=32.0, show_default=True, type=Number(0, 10_000, min_open=True, unit="px"),
              help="exg: vegetation farther than this from the point is ignored.")
@click.option("--to", "target", type=click.Choice(["yolo", "voc", "both"]), default="yolo", show_default=True)
@names_option
@force_option
@progress_option
def points_to_boxes(src: Path, out: Path, method, size_px, size_mm, gsd_mm_per_px, search_radius_px, target, names,
                    force, progress) -> None:
    """Turn per-plant point labels (points/X.txt, one x,y a line) into boxes by a stated rule.

    \b
    Example:
      cropline dataset points-to-boxes ../shared/data/maize_uav --out runs/maize_uav_boxes --rule exg
      cropline dataset points-to-boxes plots/ --out boxes/ --rule fixed-mm --size-mm 100 --gsd-mm-per-px 3.3
    """
    from cropline.datasets.convert import convert_dataset
    from cropline.datasets.point_boxes import PointBoxRule

    rule = PointBoxRule(method=method, size_px=size_px, size_mm=size_mm, gsd_mm_per_px=gsd_mm_per_px,
                        search_radius_px=search_radius_px)
    report = convert_dataset(src, out, to=target, from_format="points", names=names, rule=rule, force=force,
                             progress=progress)
    errors = report_issues(report.issues)
    click.echo(f"rule: {rule.describe()}")
    click.echo(report.summary())
    click.echo(f"wrote {out}")
    exit_for(errors)
