"""How the ``best`` loop's ground window was chosen: a small grid on tuning seeds, not on the reported ones.

The reported tables (``cropline simulate run``, ``benchmarks/control_paper_table.py``) use seeds 0–9; this grid
uses seeds 100–104, so the choice is not fitted to the numbers it is judged by. It prints, per host setting,
the mean alignment accuracy A and tracking RMSE over the speeds and both scenarios.

    .venv/bin/python benchmarks/control_tune_best.py            # about 5 minutes on 2 cores
"""

from __future__ import annotations

import itertools
import sys
from dataclasses import replace

import numpy as np

from cropline.control.field import scenario
from cropline.control.sim import BEST_LOOP, run_field

SPEEDS_KMH = (0.63, 2.25, 5.0, 15.0)
SEEDS = range(100, 105)


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    seeds = range(100, 102) if quick else SEEDS
    rows = []
    grid = itertools.product((1.0, 2.0, 3.0), (4000.0, 6000.0), ("linear", "mean"))
    for window_s, max_window_mm, fit in grid:
        host = replace(BEST_LOOP.host, window_s=window_s, max_window_mm=max_window_mm, fit=fit)
        loop = replace(BEST_LOOP, host=host)
        acc, rmse, acc15 = [], [], []
        for name in ("paper", "drift"):
            for v in SPEEDS_KMH:
                for s in seeds:
                    r = run_field(scenario(name, v), loop, seed=s)
                    acc.append(r.accuracy)
                    rmse.append(r.rmse_mm)
                    if v == 15.0:
                        acc15.append(r.accuracy)
        rows.append((window_s, max_window_mm, fit, 100 * np.mean(acc), 100 * np.mean(acc15),
                     float(np.sqrt(np.nanmean(np.square(rmse))))))
        print(f"window {window_s:.1f} s (max {max_window_mm / 1000:.0f} m) fit {fit:6s}: "
              f"A mean {rows[-1][3]:.1f} %, A at 15 km/h {rows[-1][4]:.1f} %, RMSE {rows[-1][5]:.2f} mm", flush=True)
    best = max(rows, key=lambda r: r[3] - 0.5 * r[5])
    print(f"best by A − 0.5·RMSE: window {best[0]} s, max {best[1] / 1000:.0f} m, fit {best[2]}")


if __name__ == "__main__":
    main(sys.argv[1:])
