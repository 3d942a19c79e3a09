"""How the ``best`` loop's host was chosen: host modes and settings compared on tuning seeds, not the reported ones.

The reported tables (``benchmarks/control_paper_table.py``, ``cropline simulate run``) use seeds 0–9; this script
uses seeds 100–104, so the choice is not fitted to the numbers it is judged by. Every variant uses the ``best``
loop's controller (PID Kp 6.82 Ki 0 Kd 0.34, relay hysteresis 7 %/1 %, 20 ms minimum pulse, PWM below 40 %:
chosen on cylinder step responses alone, see ``cropline.sim.sim.GROUND_LOOP``). It prints, per host variant,
the mean alignment accuracy A and tracking RMSE in both scenarios over 0.63, 2.25, 5 and 15 km/h.

    .venv/bin/python benchmarks/control_tune_best.py            # about 5 minutes on 2 cores
    .venv/bin/python benchmarks/control_tune_best.py --quick    # 2 seeds
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np

from cropline.sim.field import scenario
from cropline.sim.sim import BEST_LOOP, GROUND_LOOP, HostConfig, run_field
from cropline.sim.tracker import TrackerConfig

SPEEDS_KMH = (0.63, 2.25, 5.0, 15.0)

VARIANTS: dict[str, HostConfig] = {
    "eq12 (paper's host)": HostConfig(delay="eq12"),
    "ground, 1.5 s window, line": GROUND_LOOP.host,
    "ground, 3 s window, line": replace(GROUND_LOOP.host, window_s=3.0, max_window_mm=6000.0),
    "tracker, heading wander q=1": HostConfig(delay="tracker", tracker=TrackerConfig(heading_process=1.0)),
    "tracker, q=6": HostConfig(delay="tracker"),
    "tracker, q=20": HostConfig(delay="tracker", tracker=TrackerConfig(heading_process=20.0)),
    "tracker, two models q=0.3|20": HostConfig(delay="tracker", tracker_models=(0.3, 20.0)),
}


def main(argv: list[str]) -> None:
    seeds = range(100, 102) if "--quick" in argv else range(100, 105)
    print(f"seeds {seeds.start}..{seeds.stop - 1}, speeds {SPEEDS_KMH} km/h")
    print(f"{'host variant':30s} {'scenario':8s} {'A mean %':>8s} {'A@15 %':>7s} {'RMSE mm':>8s} {'p95 mm':>7s}")
    for name, host in VARIANTS.items():
        loop = replace(BEST_LOOP, host=host)
        for scen in ("paper", "drift"):
            runs = [(v, run_field(scenario(scen, v), loop, seed=s)) for v in SPEEDS_KMH for s in seeds]
            acc = [r.accuracy for _, r in runs]
            acc15 = [r.accuracy for v, r in runs if v == 15.0]
            rmse = float(np.sqrt(np.nanmean([r.rmse_mm ** 2 for _, r in runs])))
            p95 = float(np.nanmean([r.p95_mm for _, r in runs]))
            print(f"{name:30s} {scen:8s} {100 * np.mean(acc):8.1f} {100 * np.mean(acc15):7.1f} {rmse:8.2f} {p95:7.2f}",
                  flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
