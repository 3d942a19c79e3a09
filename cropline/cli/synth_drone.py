"""``cropline synth drone``: top-down drone-style maize seedling images with exact boxes.

A single click command; the ``synth`` group (:mod:`cropline.cli.synth`) adds it with ``add_command``.
"""

from __future__ import annotations

from pathlib import Path

import click

from cropline.cli.types import Count, Grid, Number


@click.command("drone")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="New folder for the images.")
@click.option("-n", "count", default=400, show_default=True, type=Count(1, 100_000), help="Number of images.")
@click.option("--seed", default=0, show_default=True, type=Count(0, 2**31), help="Image i depends only on (seed, i).")
@click.option("--size", default="768x576", show_default=True, type=Grid(32, 8192, metavar="WIDTHxHEIGHT"), help="WIDTHxHEIGHT in pixels.")
@click.option("--row-spacing-px", default=120.0, show_default=True, type=Number(1, 10_000, unit="px"))
@click.option("--plant-spacing-px", default=46.0, show_default=True, type=Number(1, 10_000, unit="px"))
@click.option("--leaf-length-px", default=(8.0, 18.0), show_default=True, type=click.Tuple([Number(1, 1000), Number(1, 1000)]),
              help="Range of the seedlings' leaf length (growth stage).")
@click.option("--row-angle-deg", default=(-90.0, 90.0), show_default=True, type=click.Tuple([Number(-90, 90), Number(-90, 90)]),
              help="Range of the random row direction; 0 0 for rows along the image width.")
@click.option("--weeds-per-mpx", default=40.0, show_default=True, type=Number(0, 100_000),
              help="Weeds per million pixels.")
@click.option("--label-weeds", is_flag=True, help="Label weeds as class 1 'weed' (default: unlabelled).")
@click.option("--no-voc", is_flag=True, help="Skip the LabelImg VOC XML files.")
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
@click.option("--progress/--no-progress", default=True, show_default=True)
def drone(out: Path, count: int, seed: int, size, row_spacing_px, plant_spacing_px, leaf_length_px, row_angle_deg,
          weeds_per_mpx, label_weeds, no_voc, force, progress) -> None:
    """Render top-down drone images of maize seedling rows with YOLO, VOC and point labels.

    \b
    Example:
      cropline synth drone --out drone/ -n 400 --seed 0 --size 384x384
      cropline dataset tile drone/ --out tiles/ --grid 3x3
    """
    from cropline.synth.drone import DroneSpec, generate_drone_dataset

    spec = DroneSpec(width_px=size[0], height_px=size[1], row_spacing_px=row_spacing_px,
                     plant_spacing_px=plant_spacing_px, leaf_length_px=tuple(leaf_length_px),
                     row_angle_deg=tuple(row_angle_deg), weeds_per_mpx=weeds_per_mpx, label_weeds=label_weeds)
    report = generate_drone_dataset(out, count, seed, spec, force=force, progress=progress, voc=not no_voc)
    click.echo(report.summary())
