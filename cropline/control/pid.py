"""A discrete PID for the cylinder position loop, with the paper's gains as defaults.

Units (the paper gives only the numbers Kp 6.82, Ki 0.35, Kd 0.04, tuned in AMESim–MATLAB on a 40 mm step; it
does not state their units, so cropline fixes them): the error is in **mm** of cylinder position, the output in
**percent of full valve command** (±100 % = relay fully on / proportional spool fully open), time in seconds::

    u[%] = Kp·e[mm] + Ki·∫e dt[mm·s] + Kd·de/dt[mm/s]

so Kp 6.82 saturates the valve at 14.7 mm of error. The valve mapping (:mod:`cropline.control.valve`) turns the
percentage into a relay state or a spool position.

What is added to the textbook form, and why:

- derivative on the *measurement*, through a first-order filter (time constant ``derivative_filter_s``): a new
  offset steps the setpoint every frame, and a derivative of the error would kick the valve at each one; the
  position sensor's noise and quantisation would make an unfiltered derivative chatter.
- anti-windup by conditional integration: the integral does not grow while the output is saturated in the
  direction of the error (the cylinder moving at full flow cannot go faster; winding up would overshoot).
- output limits ``±output_limit_pct``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

#: The paper's gains (Section 3.3, AMESim–MATLAB, 40 mm step), in the units above.
PAPER_KP = 6.82
PAPER_KI = 0.35
PAPER_KD = 0.04


@dataclass(frozen=True)
class PidConfig:
    """PID settings.

    Attributes:
        kp: proportional gain, %/mm.
        ki: integral gain, %/(mm·s).
        kd: derivative gain, %·s/mm.
        output_limit_pct: output is clipped to ±this.
        derivative_filter_s: time constant of the first-order filter on the measured rate, s (0: none).
        integral_limit_pct: the integral term alone is clipped to ±this (a second guard against windup).
    """

    kp: float = PAPER_KP
    ki: float = PAPER_KI
    kd: float = PAPER_KD
    output_limit_pct: float = 100.0
    derivative_filter_s: float = 0.02
    integral_limit_pct: float = 100.0

    def with_gains(self, kp: float, ki: float, kd: float) -> PidConfig:
        return replace(self, kp=kp, ki=ki, kd=kd)


class Pid:
    """Positional PID evaluated every ``period_s`` (the controller's loop period).

    ``update(setpoint, measurement)`` returns the output in % (see the module docstring for units). ``reset``
    clears the state; call it when the loop has been in neutral (watchdog) so that a stale integral does not act.
    """

    def __init__(self, config: PidConfig, period_s: float) -> None:
        if not period_s > 0:
            raise ValueError(f"Pid: period_s must be > 0, got {period_s}")
        self.config = config
        self.period_s = period_s
        self.reset()

    def reset(self) -> None:
        self.integral_pct = 0.0
        self.rate = 0.0  # filtered d(measurement)/dt, units/s
        self._last_measurement: float | None = None
        self.output_pct = 0.0

    def update(self, setpoint: float, measurement: float) -> float:
        c = self.config
        dt = self.period_s
        error = setpoint - measurement
        if self._last_measurement is not None:
            raw_rate = (measurement - self._last_measurement) / dt
            alpha = dt / (c.derivative_filter_s + dt) if c.derivative_filter_s > 0 else 1.0
            self.rate += alpha * (raw_rate - self.rate)
        self._last_measurement = measurement
        p = c.kp * error
        d = -c.kd * self.rate
        unsat = p + self.integral_pct + d
        saturated_same_way = abs(unsat) >= c.output_limit_pct and math.copysign(1, unsat) == math.copysign(1, error)
        if not saturated_same_way:
            self.integral_pct = min(max(self.integral_pct + c.ki * error * dt, -c.integral_limit_pct),
                                    c.integral_limit_pct)
        out = p + self.integral_pct + d
        self.output_pct = min(max(out, -c.output_limit_pct), c.output_limit_pct)
        return self.output_pct
