"""``cropline eval``: score row detection on CRBD and an offset run against its ground truth."""

from __future__ import annotations

import json

import click

from cropline.cli.types import Count


@click.group()
def evaluate() -> None:
    """Evaluate: CRBD crop-row accuracy (CRDA), offset error against a synthetic drive's ground truth.

    \b
    Example:
      cropline eval crbd ../shared/data/crbd --out crbd_eval/
      cropline eval offset run/offset.csv drive/ground_truth.csv
    """


@evaluate.command()
@click.argument("folder", type=click.Path(exists=True, file_okay=False))
@click.option("--method", type=click.Choice(["ours", "tmgem"]), default="ours", show_default=True,
              help="ours: ExG mask + image-space rows; tmgem: the dataset authors' shipped results.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Write crda.csv, summary.json, annotated/*.png (and tmg/*.tmg for ours) here.")
@click.option("--index", type=click.Choice(["exg", "exgr", "hsv"]), default="exg", show_default=True,
              help="Vegetation index of our method's mask.")
@click.option("--annotate", type=Count(0, 10_000), default=6, show_default=True, help="How many annotated PNGs (best to worst).")
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def crbd(folder, method, out_dir, index, annotate, force, quiet) -> None:
    """Score crop-row detection on a Crop Row Benchmark Dataset folder with the CRDA metric.

    FOLDER holds images/, gt/, classification.txt and (optionally) tmgem/. Prints the mean CRDA over the
    straight-row images, the curved ones and all of them, beside TMGEM's when its results are there.

    \b
    Example:
      cropline eval crbd ../shared/data/crbd --out crbd_eval/
      cropline eval crbd ../shared/data/crbd --method tmgem
    """
    from cropline.eval.crbd import CrbdOptions, run_crbd
    from cropline.fileio import check_writable

    if out_dir is not None:
        check_writable(out_dir, force=force)  # fail before the work, not after
    report = run_crbd(folder, method, options=CrbdOptions(index=index), out_dir=out_dir, annotate=annotate,
                      force=force, progress=not quiet)
    summary = report.summary()
    click.echo(f"CRDA ({method}): straight {summary['crda_straight']:.4f} ({summary['straight_images']} images)  "
               f"curved {summary['crda_curved']:.4f} ({summary['curved_images']})  "
               f"all {summary['crda_all']:.4f} ({summary['images']})")
    click.echo("  halves (position in classification.txt; the defaults were tuned on the even one, the odd one is "
               "held out): " + "  ".join(f"{half} straight {summary[f'{half}_crda_straight']:.4f} curved "
                                         f"{summary[f'{half}_crda_curved']:.4f}" for half in ("even", "odd")))
    if "tmgem_crda_all" in summary and method != "tmgem":
        click.echo(f"CRDA (tmgem): straight {summary['tmgem_crda_straight']:.4f}  curved "
                   f"{summary['tmgem_crda_curved']:.4f}  all {summary['tmgem_crda_all']:.4f}")
    if out_dir is not None:
        click.echo(f"wrote {out_dir}/crda.csv, summary.json, annotated/")


@evaluate.command()
@click.argument("run_csv", type=click.Path(exists=True, dir_okay=False))
@click.argument("gt_csv", type=click.Path(exists=True, dir_okay=False))
@click.option("--column", "offset_column", default="offset_mm", show_default=True,
              help="Run column to score: offset_mm (filtered), raw_offset_mm, paper_offset_mm.")
@click.option("--heading-column", default="heading_deg", show_default=True, help="Run column with the heading.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON instead of text.")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), default=None,
              help="Also write the result as JSON to this file.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              help="Write the error plot (per frame and histogram) to this PNG.")
@click.option("--force", is_flag=True, help="Replace an existing --out / --plot file.")
def offset(run_csv, gt_csv, offset_column, heading_column, as_json, out_path, plot_path, force) -> None:
    """Offset and heading error of a run against a synthetic drive's ground truth, joined on frame.

    RUN_CSV is the run's offsets.csv or its MCAP log (`cropline offset --log run.mcap`).

    Reports RMSE, 95th percentile and maximum of |error| (mm, degrees) over the frames where the run reported an
    offset, and the number of lost-row frames (state other than tracking).

    \b
    Example:
      cropline eval offset run/offset.csv drive/ground_truth.csv
      cropline eval offset run/offset.csv drive/ground_truth.csv --column paper_offset_mm --json
      cropline eval offset run.mcap drive/ground_truth.csv
      cropline eval offset run/offsets.csv drive/ground_truth.csv --plot run/errors.png
    """
    from cropline.eval.offset_eval import evaluate_offset
    from cropline.fileio import atomic_open, check_writable

    for path in (out_path, plot_path):
        if path is not None:
            check_writable(path, force=force)
    from cropline.record.mcap_log import run_offsets_csv

    with run_offsets_csv(run_csv) as run_table:  # a .mcap log → its /cropline/offset rows as a CSV
        result = evaluate_offset(run_table, gt_csv, offset_column=offset_column, heading_column=heading_column)
    if plot_path is not None:
        from cropline.eval.offset_eval import plot_offset_errors

        plot_offset_errors(result, plot_path, title=f"{run_csv} vs {gt_csv}")
    text = json.dumps(result.to_dict(), indent=2)
    if out_path is not None:
        with atomic_open(out_path) as fh:
            fh.write(text + "\n")
    if as_json:
        click.echo(text)
    else:
        for line in result.lines():
            click.echo(line)
