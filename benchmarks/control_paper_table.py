"""The issue-8 closing tables in one run: the paper's loop next to Tables 2/3, our loops at 0.63–15 km/h, the
NN-PID step test next to the second paper, and the fault checks.

Seeds 0–9 (the loops were chosen on seeds 100–104, see ``control_tune_best.py``). Every number is a simulation
with the stated model (``cropline.sim.field``, ``cropline.sim.plant``), not a field result.

    .venv/bin/python benchmarks/control_paper_table.py              # about 8 minutes on 2 shared cores
    .venv/bin/python benchmarks/control_paper_table.py --runs 3     # quicker, noisier
"""

from __future__ import annotations

import argparse

from cropline.sim.faults import Fault
from cropline.sim.field import scenario
from cropline.sim.report import fault_lines, field_table, step_table
from cropline.sim.sim import BEST_LOOP, GROUND_LOOP, PAPER_LOOP, run_field, sweep
from cropline.sim.steptest import PAPER_TEST_SPEEDS_MPS, run_step_test

ALL_SPEEDS = (0.63, 1.56, 2.25, 5.0, 10.0, 15.0)
FAULTS = ("stop@8-10", "nan@12", "unplug@14-15", "rowlost@17-19", "beyond@21-24:150")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    args = ap.parse_args()

    for scen in ("paper", "drift"):
        print(f"\n== 1{'ab'[scen == 'drift']}. Loops at 0.63 … 15 km/h — scenario {scen} "
              "(paper: PID 6.82/0.35/0.04, 10 % relay deadband, Eq. 12) ==")
        loops = [PAPER_LOOP, GROUND_LOOP, BEST_LOOP]
        res = sweep(ALL_SPEEDS, loops, runs=args.runs, base=scenario(scen, 1.0))
        print(field_table(res.summaries))

    print("\n== 2. Step test on the four-bar hitch (second paper: overshoot < 1 %, SS error max 0.932°, mean < 0.9°) ==")
    results = [run_step_test(c, speed_mps=v) for c in ("nnpid", "pid") for v in (None, *PAPER_TEST_SPEEDS_MPS)]
    print(step_table(results))

    print("\n== 3. Faults at 2.25 km/h (valve neutral within one 10 ms control period; log says why) ==")
    faults = [Fault.parse(f) for f in FAULTS]
    runs = [run_field(scenario("paper", 2.25, run_length_m=20.0), loop, seed=0, faults=faults)
            for loop in (BEST_LOOP, PAPER_LOOP)]
    for line in fault_lines(runs):
        print(line)


if __name__ == "__main__":
    main()
