"""Issue 12: the loops on the fields that break them, under the fitted perception error, decomposed.

Tables (all simulation, ``cropline.sim``; every assumption in ``docs/control_assumptions.md``):

1. the fitted perception error model (``cropline.sim.noise.SYNTHETIC_FIT``, from cropline's own synthetic drives),
   and the loops on the straight paper field under it vs the old white model;
2. the loops (estimator + tuned relay controller) on straight, drift, wavy, curved R 500 / R 200 m,
   rigid-implement and rigid + lower-link-sway fields, cab (D 6.33 m) and implement (D 1.5 m) camera, at 0.63 / 2.25 / 5 / 10 / 15 km/h:
   RMSE, p95, % of plants within ±20 mm, valve openings per minute;
3. the decomposition: estimator (Eq. 12 / tracker / world) × controller (paper PID / tuned PID / NN-PID) on
   drift, wavy and curved R 500 m at 2.25 and 15 km/h;
4. the flow sweep (6 / 20 / 40 L/min, no flow-control valve) on the force-based side-shift, relay vs
   proportional valve.

Seeds: 0–1 reported. The tuned controller (``GROUND_LOOP.controller``) was chosen on cylinder step responses
alone; the ``world`` window (0.6 s, 0.3–2.5 m, linear) was its first setting and was checked, not changed, on
seeds 100–102 of curved500 / rigid / wavy (the same scenarios, other seeds: not fully disjoint — stated).
Scenario runs are 30 m and score tracking only over seen ground (x ≥ D); the paper table
(``control_paper_table.py``) keeps the paper's 20 m cold-start protocol.

    .venv/bin/python benchmarks/control_scenarios.py            # about 12 minutes on 2 shared cores
    .venv/bin/python benchmarks/control_scenarios.py --quick    # 1 seed, 3 speeds
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import fields, replace

import numpy as np

from cropline.control.controller import ControllerConfig
from cropline.control.nnpid import NnPidConfig
from cropline.control.pid import PidConfig
from cropline.control.valve import ProportionalConfig, RelayConfig
from cropline.sim.field import CAMERA_LOOKAHEAD_MM, PerceptionConfig, scenario
from cropline.sim.noise import SYNTHETIC_FIT
from cropline.sim.plant import SideShiftConfig
from cropline.sim.report import USER_DEFINITION
from cropline.sim.sim import BEST_LOOP, FUSION_LOOP, PAPER_LOOP, WORLD_LOOP, LoopConfig, run_field, summarise

SPEEDS = (0.63, 2.25, 5.0, 10.0, 15.0)
SCENARIOS = ("paper", "drift", "wavy", "curved500", "curved200", "rigid", "sway")
FITTED = PerceptionConfig(error_model=SYNTHETIC_FIT)
WHITE = PerceptionConfig()

PAPER_CONTROLLER = PAPER_LOOP.controller
TUNED_CONTROLLER = BEST_LOOP.controller
NNPID_CONTROLLER = ControllerConfig(algorithm="nnpid", nnpid=NnPidConfig(),
                                    relay=RelayConfig(on_pct=7.0, off_pct=1.0, min_pulse_s=0.02, min_neutral_s=0.05,
                                                      pwm_full_pct=40.0, pwm_period_s=0.1))
PROPORTIONAL_CONTROLLER = ControllerConfig(pid=PidConfig(kp=6.82, ki=0.0, kd=0.34, derivative_filter_s=0.02),
                                           valve="proportional",
                                           proportional=ProportionalConfig(deadzone_compensation=0.05,
                                                                           threshold_pct=7.0))  # ≈ 1 mm deadband


def _field(name: str, speed: float, camera: str = "cab", **kw):
    return scenario(name, speed, run_length_m=30.0, score_seen_ground_only=True,
                    lookahead_mm=CAMERA_LOOKAHEAD_MM[camera], camera_mount=camera, **kw)


def _summ(loop: LoopConfig, name: str, speed: float, seeds, perception=FITTED, camera="cab", cylinder=None):
    runs = [run_field(_field(name, speed, camera), loop, perception=perception, seed=s, cylinder=cylinder)
            for s in seeds]
    return summarise(runs)


def _row(label: str, s) -> str:
    def f(v, spec):
        return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)

    return (f"{label:34s} {s.speed_kmh:6.2f} {f(s.rmse_mm, '6.1f'):>6s} {f(s.p95_mm, '6.1f'):>6s} "
            f"{f(s.within_band_pct, '6.1f'):>6s} {f(s.openings_per_min, '7.0f'):>7s} {100 * s.accuracy_mean:6.1f}")


HEAD = f"{'':34s} {'km/h':>6s} {'RMSE':>6s} {'p95':>6s} {'±20mm':>6s} {'open/m':>7s} {'A %':>6s}"


def table_noise(seeds) -> None:
    print("\n== 1. Perception error model: fitted (cropline.sim.noise.SYNTHETIC_FIT) ==")
    for f in fields(SYNTHETIC_FIT):
        if f.name in ("fit",):
            continue
        v = getattr(SYNTHETIC_FIT, f.name)
        print(f"  {f.name:20s} {v if isinstance(v, str) else format(v, '.4g')}")
    print(f"  σ of the stationary parts at 0 / 4.2 m/s: {SYNTHETIC_FIT.total_sigma_mm(0):.1f} / "
          f"{SYNTHETIC_FIT.total_sigma_mm(4.17):.1f} mm (+ run bias {SYNTHETIC_FIT.bias_mm:+.1f} ± "
          f"{SYNTHETIC_FIT.bias_sigma_mm:.1f} mm)")
    print("\n   loops on the straight paper field (30 m, scored over seen ground), white (old) vs fitted error")
    print(HEAD)
    for loop in (PAPER_LOOP, BEST_LOOP, WORLD_LOOP):
        for speed in (2.25, 15.0):
            for label, perc in (("white", WHITE), ("fitted", FITTED)):
                print(_row(f"{loop.name} / {label}", _summ(loop, "paper", speed, seeds, perception=perc)))


def table_scenarios(seeds, speeds, cameras=("cab", "implement"), names=SCENARIOS) -> None:
    print("\n== 2. Loops on every field, fitted error, tuned relay controller (paper loop: its own) ==")
    print(HEAD)
    loops = (PAPER_LOOP, BEST_LOOP, WORLD_LOOP, FUSION_LOOP)
    for camera in cameras:
        for name in names:
            for speed in speeds:
                for loop in loops:
                    s = _summ(loop, name, speed, seeds, camera=camera)
                    print(_row(f"{name:9s} {camera:9s} {loop.name}", s))
    print(USER_DEFINITION)


def table_decomposition(seeds) -> None:
    print("\n== 3. Decomposition: estimator × controller (relay valve, fitted error, cab camera) ==")
    print(HEAD)
    estimators = (("eq12", PAPER_LOOP.host), ("tracker", BEST_LOOP.host), ("world", WORLD_LOOP.host))
    controllers = (("paper PID", PAPER_CONTROLLER), ("tuned PID", TUNED_CONTROLLER), ("NN-PID", NNPID_CONTROLLER))
    for name in ("drift", "wavy", "curved500"):
        for speed in (2.25, 15.0):
            for en, host in estimators:
                for cn, ctrl in controllers:
                    loop = LoopConfig(name=f"{en}+{cn}", host=host, controller=ctrl)
                    print(_row(f"{name:9s} {en:7s} {cn}", _summ(loop, name, speed, seeds)))


def table_flow(seeds) -> None:
    print("\n== 4. Flow sweep on the force-based side-shift (no flow-control valve; closed centre; soil load "
          "0 ± 300 N; friction 600/400 N), drift field, fitted error ==")
    print(HEAD)
    for flow in (6.0, 20.0, 40.0):
        relay = SideShiftConfig(supply_flow_lpm=flow)
        prop = SideShiftConfig(supply_flow_lpm=flow, valve="proportional")
        variants = (("paper loop, relay", PAPER_LOOP, relay),
                    ("world + tuned, relay", WORLD_LOOP, relay),
                    ("world + P-D, proportional", replace(WORLD_LOOP, controller=PROPORTIONAL_CONTROLLER), prop))
        for label, loop, cyl in variants:
            for speed in (2.25, 15.0):
                s = _summ(loop, "drift", speed, seeds, cylinder=cyl)
                print(_row(f"{flow:4.0f} L/min {label}", s) +
                      f"  T̄ {s.response_eq15_s:.2f} s, unsettled runs {s.runs_unsettled}/{s.runs}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 seed, speeds 2.25 / 15")
    ap.add_argument("--only", choices=("noise", "scenarios", "decomposition", "flow"), default=None)
    ap.add_argument("--cameras", default="cab,implement", help="table 2's camera mounts, comma-separated")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), help="table 2's fields, comma-separated")
    args = ap.parse_args()
    seeds = (0,) if args.quick else (0, 1)
    speeds = (2.25, 15.0) if args.quick else SPEEDS
    t0 = time.perf_counter()
    np.seterr(all="ignore")
    if args.only in (None, "noise"):
        table_noise(seeds)
    if args.only in (None, "scenarios"):
        table_scenarios(seeds, speeds, tuple(args.cameras.split(",")), tuple(args.scenarios.split(",")))
    if args.only in (None, "decomposition"):
        table_decomposition(seeds)
    if args.only in (None, "flow"):
        table_flow(seeds)
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
