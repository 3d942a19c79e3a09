"""``cropline replay``: what an MCAP log of a run holds, and its video and offsets rebuilt from it."""

from __future__ import annotations

import click


@click.command()
@click.argument("log", type=click.Path(exists=True, dir_okay=False))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Write annotated.mp4 and offsets.csv, drawn from the log alone, into this folder.")
@click.option("--force", is_flag=True, help="Replace an existing --out folder (one cropline wrote).")
def replay(log: str, out_dir: str | None, force: bool) -> None:
    """Print an MCAP log's channels and message counts; with --out, rebuild the run's outputs from it.

    LOG is a file written by `cropline offset --log`. A log whose run was killed (no summary at its end) is read
    up to its last complete record, and says so. See docs/mcap.md.

    \b
    Example:
      cropline offset drive/drive.mp4 --calib drive/camera.yaml --out run/ --log run.mcap
      cropline replay run.mcap --out replayed/
    """
    from cropline.record.replay import replay_mcap

    result = replay_mcap(log, out_dir, force=force)
    c = result.contents
    click.echo(f"{log}: {c.bytes / 1e6:.2f} MB, {sum(c.counts.values())} messages over {c.duration_s:.2f} s"
               + ("" if c.complete else f"; unfinished: {c.problem}"))
    width = max((len(t) for t in c.channels), default=0)
    for topic, schema in c.channels.items():
        click.echo(f"  {topic:<{width}}  {c.counts.get(topic, 0):>7}  {schema}")
    if out_dir is not None:
        click.echo(f"{result.rows} offset rows, {result.frames_drawn} video frames")
        for name, path in result.outputs.items():
            click.echo(f"{name}: {path}")
