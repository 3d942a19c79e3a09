"""``cropline simulate``: closed-loop runs of the control hand-off on a desk (see :mod:`cropline.sim.sim`)."""

from __future__ import annotations

import click

from cropline.cli.types import Count, Number, NumberList
from cropline.errors import InputError


def _floats(text: str, option: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{text!r} is not a comma-separated list of numbers", field=option) from None
    if not values:
        raise InputError("needs at least one value", field=option)
    return values


_MPS = Number(0.05, 20, unit="m/s")


@click.group()
def simulate() -> None:
    """Simulate the offset → valve → cylinder loop (the papers' protocols, faults, recorded offsets)."""


@simulate.command("run")
@click.option("--speeds", type=NumberList(Number(0.1, 60, unit="km/h"), max_items=50), default="0.63,1.56,2.25", metavar="KMH,...", show_default=True, help="Forward speeds, km/h, comma-separated.")
@click.option("--loop", "loops", multiple=True, default=("paper", "best"), show_default=True,
              type=click.Choice(["paper", "ground", "best", "world", "gnss", "fusion"]),
              help="paper: the paper's PID + relay + Eq. 12; ground: odometry scheduling + ground window; "
                   "best: row-line tracker + tuned relay PID; world: seen row placed in a dead-reckoned field frame; "
                   "gnss: GNSS cross-track only; fusion: world + GNSS. Repeat to compare.")
@click.option("--scenario", "scenario_name", default="paper", show_default=True,
              type=click.Choice(["paper", "drift", "wavy", "curved500", "curved200", "rigid", "sway"]),
              help="paper: parallel start with an initial offset; drift: adds drift and steering wander; wavy, "
                   "curved500/200, rigid, sway: drift plus a wavy row, a curved row (R m), a rigid implement 2 m back (with "
                   "8 mm lower-link sway).")
@click.option("--noise-model", default="synthetic", show_default=True, metavar="FILE|synthetic|white",
              help="Perception error: a `simulate fit-noise` YAML, the model fitted to cropline's own synthetic "
                   "drives, or the plain white model of --noise-mm / --vibration-mm-per-mps.")
@click.option("--runs", default=3, show_default=True, type=click.IntRange(1, 1000), help="Runs (seeds) per speed.")
@click.option("--seed", type=Count(0, 2**31), default=0, show_default=True, help="First seed; the same seeds are used for every loop.")
@click.option("--run-length-m", type=Number(1, 10_000, unit="m"), default=20.0, show_default=True, help="Distance of each run (the paper: 20 m).")
@click.option("--initial-offset-mm", default=None, type=Number(-2000, 2000, unit="mm"), help="Offset before the run, d in Eq. 13 [50; drift 40].")
@click.option("--lookahead-mm", type=Number(0, 50_000, unit="mm"), default=6330.0, show_default=True, help="D: camera-view centre to implement.")
@click.option("--fps", type=Number(0.5, 1000, unit="Hz"), default=10.0, show_default=True, help="Perception frame rate, Hz.")
@click.option("--latency-s", type=Number(0, 10, unit="s"), default=0.15, show_default=True, help="Perception latency, capture to offset ready.")
@click.option("--noise-mm", type=Number(0, 1000, unit="mm"), default=5.0, show_default=True, help="Offset noise at standstill, mm (1 sigma).")
@click.option("--vibration-mm-per-mps", type=Number(0, 1000, unit="mm per m/s"), default=2.0, show_default=True, help="Extra offset noise per m/s of speed.")
@click.option("--offsets", "offsets_csv", type=click.Path(dir_okay=False),
              help="A `cropline offset` CSV (offset_mm, timestamp_s ...) to use instead of the perception model.")
@click.option("--offsets-fps", type=Number(0.1, 1000, unit="Hz"), default=None, help="Frame rate of --offsets when it has no time column.")
@click.option("--fault", "faults", multiple=True, metavar="KIND@START[-END]",
              help="Inject a fault: stop, nan, unplug, rowlost, beyond (e.g. stop@8-10, nan@5, beyond@6-9:250).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), help="Write summary.csv, runs.csv, events.log, PNGs.")
@click.option("--no-plots", is_flag=True, help="Skip the PNG plots.")
@click.option("--force", is_flag=True, help="Replace an existing --out folder.")
def run(speeds, loops, scenario_name, noise_model, runs, seed, run_length_m, initial_offset_mm, lookahead_mm, fps,
        latency_s, noise_mm, vibration_mm_per_mps, offsets_csv, offsets_fps, faults, out_dir, no_plots, force) -> None:
    """Field runs at each speed: alignment accuracy A (Eq. 13) next to the paper's Table 2, response time next to
    Table 3, tracking RMSE / p95 at the plants, valve openings.

    \b
    Examples:
      cropline simulate run --runs 10 --out sim/paper_speeds
      cropline simulate run --speeds 5,10,15 --loop best --scenario drift
      cropline simulate run --speeds 2.25 --loop best --fault stop@8-10 --fault nan@12 --fault unplug@14-15
      cropline simulate run --offsets run/offsets.csv --speeds 2.25 --loop best
    """
    from dataclasses import replace

    from cropline.sim.field import PerceptionConfig, measured_offsets_from_csv, scenario
    from cropline.sim.report import fault_lines, field_table, write_field_outputs
    from cropline.sim.sim import LOOPS, Fault, sweep

    if out_dir:
        from cropline.fileio import check_writable

        check_writable(out_dir, force=force)
    speed_list = list(speeds)
    overrides = {"run_length_m": run_length_m, "lookahead_mm": lookahead_mm}
    if initial_offset_mm is not None:
        overrides["initial_offset_mm"] = initial_offset_mm
    base = scenario(scenario_name, speed_list[0], **overrides)
    from cropline.sim.noise import SYNTHETIC_FIT, load_noise_model

    error_model = {"synthetic": SYNTHETIC_FIT, "white": None}.get(noise_model, None)
    if noise_model not in ("synthetic", "white"):
        error_model = load_noise_model(noise_model)
    perception = replace(PerceptionConfig(), frame_rate_hz=fps, latency_s=latency_s, noise_mm=noise_mm,
                         vibration_mm_per_mps=vibration_mm_per_mps, error_model=error_model)
    measured = measured_offsets_from_csv(offsets_csv, frame_rate_hz=offsets_fps) if offsets_csv else None
    fault_list = [Fault.parse(f) for f in faults]
    result = sweep(speed_list, [LOOPS[name] for name in dict.fromkeys(loops)], runs=runs, base=base,
                   perception=perception, seed=seed, faults=fault_list, measured=measured, progress=True)
    click.echo(f"scenario {scenario_name}: {base.run_length_m:g} m runs, initial offset {base.initial_offset_mm:g} mm, "
               f"D {base.lookahead_mm:g} mm, perception {fps:g} fps, {latency_s:g} s, "
               + (f"noise {noise_mm:g} mm + {vibration_mm_per_mps:g} mm per m/s (white)" if error_model is None
                  else f"noise model {noise_model}: {error_model.source}")
               + (f", offsets from {offsets_csv}" if offsets_csv else ""))
    click.echo(field_table(result.summaries))
    for line in fault_lines(result.runs):
        click.echo(line)
    if out_dir:
        write_field_outputs(result, out_dir, force=force, plots=not no_plots)
        click.echo(f"wrote {out_dir}/summary.csv, runs.csv, events.log" + ("" if no_plots else " and plots"))


@simulate.command("fit-noise")
@click.argument("pairs", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False))
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False), help="Noise model YAML to write.")
@click.option("--view-distance-mm", type=Number(0, 50_000, unit="mm"), default=4330.0, show_default=True,
              help="Recorded run's implement point to the view centre (the paper camera: 4.33 m).")
@click.option("--column", type=click.Choice(["offset_mm", "raw_offset_mm"]), default="offset_mm", show_default=True,
              help="Filtered offset (what the hand-off sends) or the per-frame fit.")
@click.option("--force", is_flag=True, help="Replace an existing --out file.")
def fit_noise(pairs, out_path, view_distance_mm, column, force) -> None:
    """Fit the perception error model (white + Gauss–Markov in distance + bias + scale + cab roll/pitch) to
    recorded `cropline offset` runs against their ground truth; `simulate run --noise-model` reads the file.

    PAIRS are RUN.csv GT.csv [RUN2.csv GT2.csv ...]: offsets.csv and ground_truth.csv of the same drive.

    \b
    Example:
      cropline simulate fit-noise run/offsets.csv drive/ground_truth.csv --out noise.yaml
      cropline simulate run --noise-model noise.yaml --speeds 2.25,15 --loop paper --loop world
    """
    from pathlib import Path

    from cropline.sim.noise import error_series, fit_noise_model, save_noise_model

    if len(pairs) % 2:
        raise InputError(f"needs RUN.csv GT.csv pairs, got {len(pairs)} files", field="PAIRS")
    if Path(out_path).exists() and not force:
        raise InputError("exists; pass --force to replace it", path=out_path, field="--out")
    series = [error_series(run_csv, gt_csv, lookahead_mm=view_distance_mm, column=column)
              for run_csv, gt_csv in zip(pairs[::2], pairs[1::2], strict=True)]
    model = fit_noise_model(series, source=f"fitted from {len(series)} run(s): {', '.join(pairs[::2])}")
    save_noise_model(model, out_path)
    for name in ("white_mm", "white_per_mps", "gm_sigma_mm", "gm_length_m", "bias_mm", "bias_sigma_mm", "scale_error",
                 "roll_sigma_deg", "pitch_sigma_deg", "heading_noise_deg", "outlier_probability", "lost_probability"):
        note = model.fit.get(name, "")
        click.echo(f"{name:20s} {getattr(model, name):10.4g}   {note}")
    click.echo(f"wrote {out_path}")


@simulate.command("step")
@click.option("--controller", "controllers", multiple=True, default=("nnpid", "pid"), show_default=True,
              type=click.Choice(["nnpid", "pid"]), help="Single-neuron adaptive PID and/or a fixed PID.")
@click.option("--speeds-mps", default="none,0.7,1.0,1.3", show_default=True,
              help="Tractor speeds for the paper's rate rule, m/s; 'none' = step straight to the target.")
@click.option("--targets", type=NumberList(Number(-60, 60, unit="deg"), max_items=50), default="-30,-20,-10,10,20,30", show_default=True, help="Target hitch angles, degrees.")
@click.option("--duration-s", type=Number(0.5, 3600, unit="s"), default=15.0, show_default=True, help="Length of each step.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), help="Write steps.csv and PNG plots here.")
@click.option("--no-plots", is_flag=True, help="Skip the PNG plots.")
@click.option("--force", is_flag=True, help="Replace an existing --out folder.")
def step(controllers, speeds_mps, targets, duration_s, out_dir, no_plots, force) -> None:
    """The second paper's controller test on the four-bar hitch model: overshoot and steady-state error.

    \b
    Examples:
      cropline simulate step
      cropline simulate step --controller nnpid --speeds-mps 0.7 --out sim/step
    """
    from cropline.sim.report import step_table, write_step_outputs
    from cropline.sim.steptest import run_step_test

    if out_dir:
        from cropline.fileio import check_writable

        check_writable(out_dir, force=force)
    speeds = [None if s.strip().lower() == "none" else s for s in speeds_mps.split(",") if s.strip()]
    speeds = [None if s is None else _MPS.convert(s, None, None) for s in speeds]
    target_list = list(targets)
    if any(t == 0 for t in target_list):
        raise InputError("a target of 0° is no step from the 0° start", field="--targets")
    results = [run_step_test(c, speed_mps=v, targets_deg=target_list, duration_s=duration_s)
               for c in dict.fromkeys(controllers) for v in speeds]
    click.echo(step_table(results))
    if out_dir:
        write_step_outputs(results, out_dir, force=force, plots=not no_plots)
        click.echo(f"wrote {out_dir}/steps.csv" + ("" if no_plots else " and plots"))
