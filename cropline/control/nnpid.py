"""Single-neuron adaptive PID ("neural-network PID"), as used by the second paper for the four-bar hitch.

The second paper names the controller (神经网络 PID) and cites the single-neuron form (its refs. 28–29) without
equations, so cropline implements the textbook single-neuron PID (Liu Jinkun, *Advanced PID Control*,
single-neuron adaptive PID): one neuron whose three inputs are the incremental-PID terms,

    x_i = e(k),   x_p = e(k) − e(k−1),   x_d = e(k) − 2e(k−1) + e(k−2)
    Δu(k) = K · Σ_j w̄_j x_j,   w̄_j = w_j / Σ|w|

whose weights learn by the supervised Hebb rule ``w_j ← w_j + η_j · e(k) · |u(k)| · x_j(k)``. ``K`` sets the
overall gain; the weights share it out between I, P and D, so the neuron adapts the *ratio* of the terms.

cropline's changes to the textbook, each for a reason found on the hitch model:

- ``|u|`` instead of ``u`` in the Hebb rule: the textbook examples have positive targets only; with a bipolar
  valve the signed rule learns opposite things for left and right swings.
- The increments are accumulated per term (``Σx_p = e``, ``Σx_i = Σe``, ``Σx_d = Δe``) and the output is
  ``u = clip(K · Σ_j w̄_j Σx_j, ±u_max)``, the same sum as ``u(k−1) + Δu(k)`` while unsaturated; the textbook's
  ``clip(u(k−1) + Δu(k))`` throws away the proportional kick of a large step at saturation and then stops far
  short of the target (seen: 20° short on a 30° step). The integral sum is frozen while the output is
  saturated in the error's direction (anti-windup), and so is learning (a saturated error says nothing about the
  gains).
- Integral separation (积分分离, common in the Chinese PID literature the paper draws on): the integral sums only
  while |e| < ``integral_band``. Following the rate rule's ramp, the hitch lags a few degrees behind for seconds;
  an integral of that lag overshoots when the ramp stops.
- Weights are kept ≥ ``min_weight``: a negative weight would flip a term's sign.

Units: error in the loop's unit (degrees of hitch angle in the step test), output a valve fraction in [−1, 1];
the gains are per control period (``K·w̄_i`` per period is ``Ki·dt``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NnPidConfig:
    """Single-neuron PID settings.

    Defaults were chosen on the hitch model (:class:`cropline.sim.plant.HitchConfig`, 100 Hz) by a small grid
    over gain, integral weight, integral band and learning rate on the steps −20°, 10°, 30° with and without the
    rate rule (minimising overshoot, then steady-state error); the reported step test uses all six targets.

    Attributes:
        gain: neuron gain K, output fraction per unit error per step.
        weights: initial (w_i, w_p, w_d).
        learning_rates: (η_i, η_p, η_d), per (error unit)² per output unit.
        output_limit: |u| ≤ this (valve fraction).
        min_weight: floor on each weight.
        integral_band: the integral sums only while |error| is below this (error unit; ``inf``: always).
    """

    gain: float = 0.3
    weights: tuple[float, float, float] = (0.0005, 0.95, 0.05)
    learning_rates: tuple[float, float, float] = (5e-6, 5e-5, 5e-5)
    output_limit: float = 1.0
    min_weight: float = 1e-4
    integral_band: float = 0.5


class SingleNeuronPid:
    """The adaptive neuron; ``update(setpoint, measurement)`` once per control period returns u in [−1, 1]."""

    def __init__(self, config: NnPidConfig | None = None) -> None:
        self.config = config or NnPidConfig()
        self.reset()

    def reset(self) -> None:
        self.weights = np.asarray(self.config.weights, dtype=np.float64).copy()
        self._e1 = 0.0  # e(k−1); the loop starts at rest on its target
        self._e2 = 0.0
        self._sum_i = 0.0
        self.output = 0.0

    def update(self, setpoint: float, measurement: float) -> float:
        c = self.config
        e = setpoint - measurement
        x = np.array([e, e - self._e1, e - 2 * self._e1 + self._e2])
        w_bar = self.weights / np.abs(self.weights).sum()
        gain = c.gain * w_bar
        p, d = gain[1] * e, gain[2] * (e - self._e1)
        unsat = p + gain[0] * (self._sum_i + e) + d
        if abs(e) < c.integral_band and not (abs(unsat) >= c.output_limit and unsat * e > 0):
            self._sum_i += e
        u = float(np.clip(p + gain[0] * self._sum_i + d, -c.output_limit, c.output_limit))
        if abs(u) < c.output_limit:  # no learning while saturated: the error then says nothing about the gains
            self.weights = np.maximum(self.weights + np.asarray(c.learning_rates) * e * abs(u) * x, c.min_weight)
        self._e2, self._e1 = self._e1, e
        self.output = u
        return u
