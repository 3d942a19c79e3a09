"""Tables and output files for simulated runs, with the papers' figures alongside ours.

The CLI (``cropline simulate``) and the benchmark scripts print through here, so that every table that claims a
comparison puts the paper's number and ours in the same row.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path

from cropline.fileio import atomic_dir

#: First paper, Table 2 (alignment accuracy, %, mean of 3 runs) and Table 3 (response time, s).
PAPER_ACCURACY_PCT: dict[float, float] = {0.63: 91.8, 1.56: 88.7, 2.25: 87.4}
PAPER_RESPONSE_S: dict[float, float] = {0.63: 1.4, 1.56: 0.8, 2.25: 0.5}
#: Second paper, controller test: overshoot < 1 %, max steady-state error 0.932°, mean < 0.9°.
PAPER_STEP_OVERSHOOT_PCT = 1.0
PAPER_STEP_MAX_SS_DEG = 0.932
PAPER_STEP_MEAN_SS_DEG = 0.9


def _fmt(value: float, spec: str, missing: str = "—") -> str:
    return missing if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


#: The papers' definitions, quoted (translated from the first paper, section 4.2), printed under the tables.
EQ13_DEFINITION = (
    "A (Eq. 13): A_i = 1 − d_i/d × 100 %, Ā = (1/3)·Σ A_i — 'd_i: after the run, the horizontal distance on the foam "
    "board between the hanging nut and the crop row (mm); d: that distance before the run, i.e. the offset (mm)'. "
    "Here d = |implement offset| at the start of the run, d_i = |implement offset| at its end (one sample, as the "
    "paper's tape measure); ± is the spread (std) over runs, (min) the worst run.")
EQ14_DEFINITION = (
    "T (Eq. 14/15): t_i = t_a_i − t_b_i, T̄_i = (1/n)·Σ t_i over every correction action of a run, T̄ = (1/3)·Σ T̄_i — "
    "'t_b: the Unix time the GUI shows for the offset output; t_a: the time the MCU's RTC records when the "
    "cylinder position data starts to almost no longer change'. Here an action starts when the valve opens with "
    "the rod at rest; t_b = output time of the last offset frame sent before that; t_a = start of the first "
    f"≥ {0.15:g} s with the valve neutral and the rod < 2 mm/s. 'unset' = runs with no completed action (left out "
    "of T̄ and counted, never dropped); 'open' = actions of all runs that never came to rest. 'first s' = the first "
    "correction only (the old, non-paper number).")
USER_DEFINITION = (
    "RMSE / p95: |implement offset| at the plants (every 300 mm) after the first correction; ±20 mm: % of those "
    "plants passed within the hoe's safe band (chosen ±20 mm); open/min: valve openings per minute of run.")


def field_table(summaries: Sequence, *, definitions: bool = True) -> str:
    """One row per (loop, speed): Eq. 13 Ā ± spread next to Table 2, Eq. 14/15 T̄ next to Table 3 with the
    unsettled runs and actions counted, then RMSE, p95, % within ±20 mm and valve openings per minute; the
    papers' definitions printed under it."""
    head = (f"{'loop':7s} {'km/h':>6s} {'runs':>4s} {'A %':>6s} {'±':>5s} {'(min)':>6s} {'paper A':>7s} "
            f"{'T̄ s':>6s} {'paper':>5s} {'unset':>5s} {'open':>9s} {'first s':>7s} {'RMSE':>6s} {'p95':>6s} "
            f"{'±20mm%':>6s} {'open/min':>8s}")
    lines = [head, "-" * len(head)]
    for s in summaries:
        paper_a = PAPER_ACCURACY_PCT.get(round(s.speed_kmh, 2), math.nan)
        paper_r = PAPER_RESPONSE_S.get(round(s.speed_kmh, 2), math.nan)
        lines.append(
            f"{s.loop:7s} {s.speed_kmh:6.2f} {s.runs:4d} {100 * s.accuracy_mean:6.1f} {100 * s.accuracy_std:5.1f} "
            f"{100 * s.accuracy_min:6.1f} {_fmt(paper_a, '7.1f'):>7s} {_fmt(s.response_eq15_s, '6.2f'):>6s} "
            f"{_fmt(paper_r, '5.1f'):>5s} {s.runs_unsettled:5d} {f'{s.actions_unsettled}/{s.actions}':>9s} "
            f"{_fmt(s.response_first_s, '7.2f'):>7s} {_fmt(s.rmse_mm, '6.1f'):>6s} {_fmt(s.p95_mm, '6.1f'):>6s} "
            f"{_fmt(s.within_band_pct, '6.1f'):>6s} {_fmt(s.openings_per_min, '8.1f'):>8s}")
    if definitions:
        lines += ["", EQ13_DEFINITION, EQ14_DEFINITION, USER_DEFINITION]
    return "\n".join(lines)


def fault_lines(runs: Sequence) -> list[str]:
    """One line per injected fault of each run: what was checked, pass or fail, and the watchdog's log."""
    out = []
    for r in runs:
        for fc in r.fault_checks:
            f = fc.fault
            out.append(f"{r.loop} {r.speed_kmh:g} km/h seed {r.seed}: {f.kind} {f.start_s:g}-{f.end_s:g} s: "
                       f"{'PASS' if fc.passed else 'FAIL'}: {fc.detail}")
            out.extend(f"    log: {reason}" for reason in fc.reasons[:6])
    return out


def write_field_outputs(result, out_dir: str | Path, *, force: bool, plots: bool = True) -> Path:
    """``summary.csv``, ``runs.csv``, ``summary.json``, ``events.log`` and one PNG per (loop, speed) in ``out_dir``."""
    with atomic_dir(out_dir, force=force) as tmp:
        keys = ["loop", "speed_kmh", "runs", "accuracy_mean", "accuracy_min", "accuracy_std", "response_eq15_s",
                "runs_unsettled", "actions", "actions_unsettled", "response_first_s", "rmse_mm", "p95_mm",
                "within_band_pct", "openings_per_min", "switches_mean", "final_abs_mean_mm"]
        with (tmp / "summary.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([*keys, "paper_accuracy_pct", "paper_response_s"])
            for s in result.summaries:
                w.writerow([getattr(s, k) for k in keys] + [PAPER_ACCURACY_PCT.get(round(s.speed_kmh, 2), ""),
                                                          PAPER_RESPONSE_S.get(round(s.speed_kmh, 2), "")])
        run_keys = ["loop", "speed_kmh", "seed", "accuracy", "response_s", "response_mean_s", "corrections_done",
                    "corrections_unsettled", "rmse_mm", "p95_mm", "within_band_pct", "openings_per_min",
                    "switches", "initial_offset_mm", "final_offset_mm", "frames_sent", "frames_dropped",
                    "decoder_errors"]
        with (tmp / "runs.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(run_keys)
            for r in result.runs:
                w.writerow([getattr(r, k) for k in run_keys])
        (tmp / "summary.json").write_text(json.dumps(
            [{k: getattr(s, k) for k in keys} for s in result.summaries], indent=2, default=float))
        with (tmp / "events.log").open("w") as fh:
            for r in result.runs:
                for t, text in r.events:
                    fh.write(f"{r.loop} {r.speed_kmh:g} km/h seed {r.seed} t={t:.3f} s: {text}\n")
            for line in fault_lines(result.runs):
                fh.write(line + "\n")
        if plots:
            from cropline.sim.plots import plot_field_run

            seen = set()
            for r in result.runs:
                key = (r.loop, r.speed_kmh)
                if key in seen:
                    continue
                seen.add(key)
                plot_field_run(r, tmp / f"run_{r.loop}_{r.speed_kmh:g}kmh_seed{r.seed}.png")
    return Path(out_dir)


def step_table(results: Sequence) -> str:
    """One row per (controller, speed): max overshoot, max and mean steady-state error, next to the paper."""
    head = f"{'controller':10s} {'speed':>9s} {'overshoot %':>11s} {'SS max °':>9s} {'SS mean °':>9s} {'settle max s':>12s}"
    lines = [head, "-" * len(head)]
    for r in results:
        speed = "no rule" if r.speed_mps is None else f"{r.speed_mps:.1f} m/s"
        settle = max((t.metrics.settling_time_s for t in r.traces), default=math.nan)
        lines.append(f"{r.controller:10s} {speed:>9s} {r.max_overshoot_pct:11.2f} {r.max_steady_state_error_deg:9.3f} "
                     f"{r.mean_steady_state_error_deg:9.3f} {_fmt(settle, '12.2f'):>12s}")
    lines.append(f"{'paper':10s} {'0.7-1.3':>9s} {'< ' + str(PAPER_STEP_OVERSHOOT_PCT):>11s} "
                 f"{PAPER_STEP_MAX_SS_DEG:9.3f} {'< ' + str(PAPER_STEP_MEAN_SS_DEG):>9s} {'—':>12s}")
    return "\n".join(lines)


def write_step_outputs(results: Sequence, out_dir: str | Path, *, force: bool, plots: bool = True) -> Path:
    """``steps.csv`` (one row per step) and one PNG per (controller, speed) in ``out_dir``."""
    with atomic_dir(out_dir, force=force) as tmp:
        with (tmp / "steps.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["controller", "speed_mps", "target_deg", "overshoot_pct", "steady_state_error_deg",
                        "max_steady_state_error_deg", "rise_time_s", "settling_time_s"])
            for r in results:
                for t in r.traces:
                    m = t.metrics
                    w.writerow([r.controller, "" if r.speed_mps is None else r.speed_mps, m.target, m.overshoot_pct,
                                m.steady_state_error, m.max_steady_state_error, m.rise_time_s, m.settling_time_s])
        if plots:
            from cropline.sim.plots import plot_step_test

            for r in results:
                speed = "norule" if r.speed_mps is None else f"{r.speed_mps:g}mps"
                traces = [(f"target {t.metrics.target:g}°", t.time_s, t.angle_deg, t.metrics.target) for t in r.traces]
                title = (f"{r.controller} step test, {'no rate rule' if r.speed_mps is None else f'{r.speed_mps:g} m/s'}: "
                         f"overshoot ≤ {r.max_overshoot_pct:.2f} %, SS error max {r.max_steady_state_error_deg:.3f}°")
                plot_step_test(traces, tmp / f"step_{r.controller}_{speed}.png", title)
    return Path(out_dir)
