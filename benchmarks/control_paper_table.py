"""The first paper's Tables 2/3 re-scored as the paper defines them, the d sweep, the NN-PID step test next to a
plain PID on a hitch with the paper's rod speed, and the fault checks on the spool and the rod.

1. Eq. 13 Ā and Eq. 14/15 T̄ (every correction action) at 0.63 / 1.56 / 2.25 km/h next to Tables 2/3, 3 runs as
   the paper (and more with ``--runs``), unsettled runs and actions counted, with RMSE / p95 / ±20 mm / openings
   per minute beside them; under the fitted perception error (``cropline.sim.noise.SYNTHETIC_FIT``) and the old
   white model. The paper's protocol: 20 m, tractor parallel to a straight row, cold start.
2. The d sweep: Ā for d = 25 / 50 / 100 mm (the paper never gives d), its run-to-run spread.
3. The second paper's step test: NN-PID with and without its integral band next to a plain PID, on the issue-8
   hitch (15 °/s) and on a hitch with the paper's 1.2 m/min rod (≈ 6 °/s), sensor noise, a wider deadzone and
   leakage.
4. Faults at 2.25 km/h, scored on the spool and the rod over the whole fault window.

Seeds 0..runs−1. Every number is a simulation with the stated model (``cropline.sim``), not a field result.

    .venv/bin/python benchmarks/control_paper_table.py              # about 3 minutes on 2 shared cores
    .venv/bin/python benchmarks/control_paper_table.py --runs 10    # the spread over more seeds
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from cropline.control.nnpid import NnPidConfig
from cropline.sim.faults import Fault
from cropline.sim.field import PerceptionConfig, scenario
from cropline.sim.noise import SYNTHETIC_FIT
from cropline.sim.plant import SideShiftConfig
from cropline.sim.report import PAPER_ACCURACY_PCT, fault_lines, field_table, step_table
from cropline.sim.sim import BEST_LOOP, PAPER_LOOP, WORLD_LOOP, run_field, sweep
from cropline.sim.steptest import PAPER_ROD_HITCH, run_step_test

PAPER_SPEEDS = (0.63, 1.56, 2.25)
FAULTS = ("stop@8-10", "nan@12", "unplug@14-15", "rowlost@17-19", "beyond@21-24:150")


def table_paper(runs: int) -> None:
    for label, perc in (("fitted error (SYNTHETIC_FIT)", PerceptionConfig(error_model=SYNTHETIC_FIT)),
                        ("white error (issue-8 model: 5 mm + 2 mm per m/s)", PerceptionConfig())):
        print(f"\n== 1. Tables 2/3 as defined, {runs} runs per speed, {label}; d = 50 mm ==")
        res = sweep(PAPER_SPEEDS, [PAPER_LOOP, BEST_LOOP, WORLD_LOOP], runs=runs, base=scenario("paper", 1.0),
                    perception=perc)
        print(field_table(res.summaries, definitions=label.startswith("white")))
        per_run = [r for r in res.runs if r.loop == "paper"]
        print("   paper loop per run (A %, T̄_i s, actions done/unsettled):")
        for v in PAPER_SPEEDS:
            rs = [r for r in per_run if r.speed_kmh == v]
            cells = ", ".join(f"{100 * r.accuracy:.1f} / {r.response_mean_s:.2f} / {r.corrections_done}/"
                              f"{r.corrections_unsettled}" for r in rs)
            print(f"     {v:4.2f} km/h: {cells}")


def table_d_sweep(runs: int) -> None:
    print(f"\n== 2. d sweep: Ā (Eq. 13) ± std over {runs} runs, min–max; fitted error ==")
    print(f"{'loop':7s} {'km/h':>5s} " + " ".join(f"{'d=' + str(d) + ' mm':>22s}" for d in (25, 50, 100))
          + f" {'paper':>6s}")
    perc = PerceptionConfig(error_model=SYNTHETIC_FIT)
    for loop in (PAPER_LOOP, WORLD_LOOP):
        for v in PAPER_SPEEDS:
            cells = []
            for d in (25.0, 50.0, 100.0):
                acc = np.array([run_field(scenario("paper", v, initial_offset_mm=d), loop, perception=perc,
                                          seed=s).accuracy for s in range(runs)]) * 100
                cells.append(f"{acc.mean():6.1f} ± {acc.std():4.1f} [{acc.min():5.1f},{acc.max():5.1f}]")
            print(f"{loop.name:7s} {v:5.2f} " + " ".join(f"{c:>22s}" for c in cells)
                  + f" {PAPER_ACCURACY_PCT[v]:6.1f}")
    print("   Table 2's own spread is 0.9 / 3.3 / 2.0 points (min–max of its 3 runs).")


def table_steps() -> None:
    print("\n== 3. Step test (second paper: overshoot < 1 %, SS error max 0.932°, mean < 0.9°) ==")
    no_band = NnPidConfig(integral_band=math.inf)
    for label, hitch in (("issue-8 hitch, 15 °/s, ideal sensor", None),
                         ("paper rod 1.2 m/min ≈ 6 °/s, σ 0.05°, 10 % overlap, 5 %/s leak", PAPER_ROD_HITCH)):
        print(f"\n   {label}")
        results = []
        for v in (None, 0.7, 1.0, 1.3):
            kw = {} if hitch is None else {"hitch": hitch}
            results.append(run_step_test("nnpid", speed_mps=v, **kw))
            r = run_step_test("nnpid", speed_mps=v, nnpid=no_band, **kw)
            results.append(type(r)(controller="nnpid-noband", speed_mps=r.speed_mps, traces=r.traces))
            results.append(run_step_test("pid", speed_mps=v, **kw))
        print(step_table(results))
    print("\n   plant changed under the same gains (no rate rule): does the adaptive neuron buy anything?")
    from dataclasses import replace

    print(f"   {'hitch':24s} {'controller':13s} {'overshoot %':>11s} {'SS max °':>9s} {'SS mean °':>9s}")
    for label, h in (("rate halved (3 °/s)", replace(PAPER_ROD_HITCH, max_rate_deg_s=3.0)),
                     ("rate doubled (12 °/s)", replace(PAPER_ROD_HITCH, max_rate_deg_s=12.0)),
                     ("leak ×4 (20 %/s)", replace(PAPER_ROD_HITCH, centring_leak_per_s=0.2))):
        for name, controller, kw in (("nnpid", "nnpid", {}), ("nnpid-noband", "nnpid", {"nnpid": no_band}),
                                     ("pid", "pid", {})):
            r = run_step_test(controller, speed_mps=None, hitch=h, duration_s=12.0, **kw)
            print(f"   {label:24s} {name:13s} {r.max_overshoot_pct:11.2f} {r.max_steady_state_error_deg:9.3f} "
                  f"{r.mean_steady_state_error_deg:9.3f}")


def table_faults() -> None:
    print("\n== 4. Faults at 2.25 km/h: valve command neutral within one period, then the SPOOL neutral and the "
          "ROD at rest over the whole fault window ==")
    faults = [Fault.parse(f) for f in FAULTS]
    for cyl_label, cyl in (("speed-source relay cylinder", None),
                           ("force-based side-shift, closed centre", SideShiftConfig()),
                           ("force-based side-shift, FLOAT centre, 800 N soil load", SideShiftConfig(
                               centre="float", soil_load_mean_n=800.0))):
        print(f"\n   {cyl_label}")
        runs = [run_field(scenario("paper", 2.25, run_length_m=20.0), loop, seed=0, faults=faults, cylinder=cyl)
                for loop in (BEST_LOOP, PAPER_LOOP)]
        for line in fault_lines(runs):
            if not line.startswith("    log:"):
                print("   " + line)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    t0 = time.perf_counter()
    table_paper(args.runs)
    table_d_sweep(args.runs)
    table_steps()
    table_faults()
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
