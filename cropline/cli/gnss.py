"""``cropline gnss``: GNSS cross-track error from NMEA, as an offset source (see :mod:`cropline.gnss.nmea`)."""

from __future__ import annotations

import click

from cropline.cli.types import Number


@click.group()
def gnss() -> None:
    """GNSS deviation from an A-B line (NMEA GGA/RMC/VTG from a log file or a serial port)."""


@gnss.command("xte")
@click.argument("source")
@click.option("--a", "a_text", required=True, metavar="LAT,LON", help="Point A of the line, decimal degrees.")
@click.option("--b", "b_text", required=True, metavar="LAT,LON", help="Point B of the line, decimal degrees.")
@click.option("--line-offset-mm", type=Number(-1e7, 1e7, unit="mm"), default=0.0, show_default=True,
              help="The target path lies this far right of A→B (e.g. a seed row 150 mm from the stubble row).")
@click.option("--strict", is_flag=True, help="Stop at the first bad NMEA sentence instead of skipping it.")
@click.option("--out", "out_csv", type=click.Path(dir_okay=False), help="Write time_s, xte_mm, along_m, speed_mps, ... CSV.")
@click.option("--plot", "plot_png", type=click.Path(dir_okay=False), default=None,
              help="Write the cross-track error against distance (and speed) as a PNG [default: beside --out].")
@click.option("--send", "send_spec", default=None, metavar="SPEC",
              help="Also send each fix's cross-track error as an offset frame (serial:PORT@BAUD, udp:HOST:PORT).")
@click.option("--force", is_flag=True, help="Overwrite --out.")
def xte(source, a_text, b_text, line_offset_mm, strict, out_csv, plot_png, send_spec, force) -> None:
    """Cross-track error (mm, positive = right of A→B, the project's offset sign) and speed of every fix.

    SOURCE is an NMEA log file or serial:PORT[@BAUD] (default 9600 baud).

    \b
    Examples:
      cropline gnss xte drive.nmea --a 45.000000,7.000000 --b 45.001000,7.000000 --out xte.csv  # + xte.png
      cropline gnss xte serial:/dev/ttyUSB1@115200 --a 45.0,7.0 --b 45.001,7.0 --send udp:127.0.0.1:5005
    """
    from pathlib import Path

    import numpy as np

    from cropline.fileio import check_output, check_writable
    from cropline.gnss.nmea import (
        ABLine,
        NmeaStats,
        cross_track_series,
        open_nmea,
        parse_lat_lon,
        read_fixes,
        write_cross_track_csv,
    )

    if plot_png is None and out_csv:
        plot_png = str(Path(out_csv).with_suffix(".png"))
        check_output(plot_png, force=force, option="--plot")
    for path in (out_csv, plot_png):
        if path:
            check_writable(path, force=force)
    line = ABLine.from_points(parse_lat_lon(a_text, field="--a"), parse_lat_lon(b_text, field="--b"),
                              line_offset_mm=line_offset_mm)
    stats = NmeaStats()
    fixes = read_fixes(open_nmea(source), stats=stats, strict=strict, source=source)
    if send_spec:
        from cropline.gnss.nmea import send_cross_track

        fixes = send_cross_track(fixes, line, send_spec)
    series = cross_track_series(fixes, line)
    click.echo(f"line A→B: {line.length_m:.2f} m, bearing {line.bearing_deg:.2f}°"
               + (f", target {line_offset_mm:g} mm right of it" if line_offset_mm else ""))
    click.echo(f"{stats.lines} sentences: {stats.fixes} fixes, {stats.no_fix} epochs without a fix, {stats.bad} bad, "
               f"{stats.ignored} other types" + (f" (first bad: {stats.first_error})" if stats.bad else ""))
    if len(series.xte_mm):
        x = series.xte_mm
        click.echo(f"cross-track error: mean {x.mean():.1f} mm, RMS {np.sqrt(np.mean(x * x)):.1f} mm, "
                   f"min {x.min():.1f}, max {x.max():.1f} mm; along {series.along_m[0]:.2f} .. {series.along_m[-1]:.2f} m; "
                   f"speed median {np.nanmedian(series.speed_mps) if np.isfinite(series.speed_mps).any() else float('nan'):.2f} m/s")
    if out_csv:
        write_cross_track_csv(series, out_csv)
        click.echo(f"wrote {out_csv}")
    if plot_png and len(series.xte_mm):
        from cropline.gnss.nmea import plot_cross_track

        plot_cross_track(series, plot_png, title=str(source))
        click.echo(f"wrote {plot_png}")
