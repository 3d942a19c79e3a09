"""The second paper's controller test on the four-bar hitch model: target angles from −30° to 30°.

The paper (Section 3.3) feeds ±30° deviation signals at tractor speeds 0.7, 1.0 and 1.3 m/s to its neural-network
PID driving the proportional valve, and reports a maximum steady-state error of 0.932°, overshoot below 1 % and a
mean steady-state error below 0.9°. Its figure is not reproducible from the text, so cropline's protocol is
stated here: from rest at 0°, one step to each target in :data:`STEP_TARGETS_DEG`, ``duration_s`` long, the
controller at 100 Hz, the plant at 1 kHz; the target passes through the paper's deadband / speed-dependent rate
rule (:mod:`cropline.control.setpoint`) at the given speed, or goes straight to the controller when ``speed_mps``
is None. Overshoot is % of the step; steady-state error is the mean |error| over the last 2 s.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cropline.control.nnpid import NnPidConfig, SingleNeuronPid
from cropline.control.pid import Pid, PidConfig
from cropline.control.setpoint import DeadbandRateLimiter, RateRule
from cropline.sim.metrics import StepMetrics, step_metrics
from cropline.sim.plant import HitchConfig, HitchPlant

STEP_TARGETS_DEG: tuple[float, ...] = (-30.0, -20.0, -10.0, 10.0, 20.0, 30.0)
PAPER_TEST_SPEEDS_MPS: tuple[float, ...] = (0.7, 1.0, 1.3)
PLANT_DT_S = 0.001
CONTROL_PERIOD_S = 0.01
DEFAULT_DURATION_S = 15.0
#: The second paper's cylinder on the hitch: rod speed 1.2 m/min = 20 mm/s on a lever arm of ~190 mm (chosen: the
#: paper gives the 500 mm links, not where the cylinder attaches) is 6 °/s of swing, not the issue-8 model's 15 °/s;
#: sensor noise σ 0.05° (half the PD-3806's 0.1° linear accuracy), 10 % spool overlap, 5 %/s centring leak (chosen).
PAPER_ROD_HITCH = HitchConfig(max_rate_deg_s=6.0, sensor_noise_deg=0.05, spool_deadzone=0.10,
                              centring_leak_per_s=0.05)
#: A conventional PID for comparison, in % of spool per degree: the neuron's initial gains made fixed
#: (Kp = K·w̄_p, Ki = K·w̄_i/dt, Kd = K·w̄_d·dt), without its integral separation and learning.
COMPARISON_PID = PidConfig(kp=28.5, ki=1.5, kd=0.015, derivative_filter_s=0.02)


@dataclass(frozen=True)
class StepTrace:
    """One step: the scores and the recorded response (shape ``(N,)`` arrays at the control period)."""

    controller: str
    speed_mps: float | None
    metrics: StepMetrics
    time_s: np.ndarray
    angle_deg: np.ndarray
    setpoint_deg: np.ndarray


@dataclass(frozen=True)
class StepTestResult:
    """All steps of one controller at one speed, with the paper-style summary."""

    controller: str
    speed_mps: float | None
    traces: tuple[StepTrace, ...]

    @property
    def max_overshoot_pct(self) -> float:
        return max(t.metrics.overshoot_pct for t in self.traces)

    @property
    def max_steady_state_error_deg(self) -> float:
        return max(t.metrics.steady_state_error for t in self.traces)

    @property
    def mean_steady_state_error_deg(self) -> float:
        return float(np.mean([t.metrics.steady_state_error for t in self.traces]))


def run_step(controller: str, target_deg: float, *, speed_mps: float | None = None, hitch: HitchConfig | None = None,
             nnpid: NnPidConfig | None = None, pid: PidConfig | None = None, duration_s: float = DEFAULT_DURATION_S,
             seed: int = 0) -> StepTrace:
    """One step from rest at 0° to ``target_deg`` with ``controller`` = ``"nnpid"`` or ``"pid"``."""
    if controller not in ("nnpid", "pid"):
        raise ValueError(f"controller must be 'nnpid' or 'pid', got {controller!r}")
    rng = np.random.default_rng(seed)
    plant = HitchPlant(hitch)
    neuron = SingleNeuronPid(nnpid)
    fixed = Pid(pid or COMPARISON_PID, CONTROL_PERIOD_S)
    shaper = DeadbandRateLimiter(RateRule.paper_hitch_deg(), 0.0) if speed_mps is not None else None
    every = int(round(CONTROL_PERIOD_S / PLANT_DT_S))
    n = int(round(duration_s / PLANT_DT_S))
    t_rec, a_rec, s_rec = [], [], []
    u = 0.0
    for i in range(n):
        if i % every == 0:
            setpoint = shaper.update(target_deg, speed_mps, CONTROL_PERIOD_S) if shaper else target_deg
            measured = plant.measure(rng)
            if controller == "nnpid":
                u = neuron.update(setpoint, measured)
            else:
                u = fixed.update(setpoint, measured) / 100.0
            t_rec.append(i * PLANT_DT_S)
            a_rec.append(plant.angle_deg)
            s_rec.append(setpoint)
        plant.step(u, PLANT_DT_S)
    t, a = np.asarray(t_rec), np.asarray(a_rec)
    return StepTrace(controller=controller, speed_mps=speed_mps, metrics=step_metrics(t, a, 0.0, target_deg),
                     time_s=t, angle_deg=a, setpoint_deg=np.asarray(s_rec))


def run_step_test(controller: str = "nnpid", *, speed_mps: float | None = None,
                  targets_deg: Sequence[float] = STEP_TARGETS_DEG, **kwargs) -> StepTestResult:
    """Every target of the protocol for one controller at one speed (see the module docstring)."""
    traces = tuple(run_step(controller, tgt, speed_mps=speed_mps, seed=k, **kwargs) for k, tgt in enumerate(targets_deg))
    return StepTestResult(controller=controller, speed_mps=speed_mps, traces=traces)
