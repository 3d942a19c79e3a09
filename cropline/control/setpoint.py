"""The second paper's setpoint rule: ignore small changes, and move at a rate that falls with forward speed.

Its main program (Section 3.2) reads the deviation angle change Δφ from GNSS; if |Δφ| < 5° it does nothing,
otherwise it reads the forward speed V and limits the hitch's swing rate ω by speed band:

=================  ==========================
V (m/s)            ω (rad/s)
=================  ==========================
[0, 0.7)           0.151 < ω ≤ 0.212
[0.7, 1.0)         0.087 < ω ≤ 0.151
[1.0, 1.3]         0     < ω ≤ 0.087
=================  ==========================

so that the furrow openers in the soil are not wrenched sideways. The paper says ω is "fine-tuned by Δφ" inside
each band without a formula; cropline takes ω = lo + (hi − lo)·min(|Δφ|/Δφ_full, 1), with Δφ_full the full
±30° swing, i.e. big corrections move at the band's top rate. Above 1.3 m/s the slowest band applies.

:class:`DeadbandRateLimiter` applies the rule to any setpoint unit (degrees for the hitch, mm for the cylinder):
the target it tracks changes only when the request differs from it by at least ``deadband``; the output then
ramps toward the target at the band's rate, and over the last ``approach_time_s`` it slows down exponentially
(rate ≤ gap / approach_time_s) instead of stopping dead — a hard stop at full rate makes the hitch, an
underdamped mass on an oil column, overshoot by a few percent (cropline's choice; the paper is silent).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: The paper's bands: (speed_lo_mps, speed_hi_mps, rate_lo_rad_s, rate_hi_rad_s).
PAPER_RATE_BANDS_RAD_S: tuple[tuple[float, float, float, float], ...] = (
    (0.0, 0.7, 0.151, 0.212),
    (0.7, 1.0, 0.087, 0.151),
    (1.0, math.inf, 0.0, 0.087),
)
PAPER_DEADBAND_DEG = 5.0
PAPER_FULL_SWING_DEG = 30.0


@dataclass(frozen=True)
class RateRule:
    """A deadband and speed bands of allowed rates, in one setpoint unit.

    Attributes:
        deadband: requests closer than this to the current target are ignored (setpoint unit).
        bands: (speed_lo_mps, speed_hi_mps, rate_lo, rate_hi) rows, rates in setpoint unit per second.
        full_scale: |Δ| at which the band's top rate is used (setpoint unit).
        approach_time_s: time constant of the final exponential approach (0: ramp to a dead stop).
    """

    deadband: float
    bands: tuple[tuple[float, float, float, float], ...]
    full_scale: float
    approach_time_s: float = 0.3

    @classmethod
    def paper_hitch_deg(cls) -> RateRule:
        """The second paper's rule in degrees and degrees per second."""
        deg = math.degrees
        return cls(deadband=PAPER_DEADBAND_DEG, full_scale=PAPER_FULL_SWING_DEG,
                   bands=tuple((lo, hi, deg(r0), deg(r1)) for lo, hi, r0, r1 in PAPER_RATE_BANDS_RAD_S))

    def rate(self, delta: float, speed_mps: float) -> float:
        """Allowed rate (unit/s) for a change ``delta`` at ``speed_mps`` (NaN speed: the slowest band)."""
        band = self.bands[-1]
        if math.isfinite(speed_mps):
            for row in self.bands:
                if row[0] <= speed_mps < row[1]:
                    band = row
                    break
        _, _, lo, hi = band
        return lo + (hi - lo) * min(abs(delta) / self.full_scale, 1.0)


class DeadbandRateLimiter:
    """Shape a stream of requested setpoints by a :class:`RateRule`; call ``update`` once per control period."""

    def __init__(self, rule: RateRule, initial: float = 0.0) -> None:
        self.rule = rule
        self.reset(initial)

    def reset(self, value: float) -> None:
        self.target = value  # the accepted request
        self.output = value  # the ramped setpoint
        self._rate = 0.0

    def update(self, request: float, speed_mps: float, dt_s: float) -> float:
        if math.isfinite(request) and abs(request - self.target) >= self.rule.deadband:
            self.target = request
            self._rate = self.rule.rate(request - self.output, speed_mps)
        gap = self.target - self.output
        rate = self._rate
        if self.rule.approach_time_s > 0:
            rate = min(rate, abs(gap) / self.rule.approach_time_s)
        step = rate * dt_s
        self.output = self.target if abs(gap) <= step else self.output + math.copysign(step, gap)
        return self.output
