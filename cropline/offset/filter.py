"""Temporal filter for the offset: a Kalman filter with gating, coasting and an explicit lost state.

State ``[offset_mm, heading_deg]`` of the implement relative to the target row. Between frames the offset
drifts with the heading when the forward speed is known (``d' = d + V·Δt·sin ψ``) and as a random walk
otherwise. Measurements are gated: one more than ``gate_sigma`` standard deviations away, or farther than
``jump_fraction`` of a row spacing from the prediction (a jump to the neighbouring row), is rejected. Without an
accepted measurement the filter *coasts* on its prediction for at most ``max_coast_s``, then declares the row
**lost** and reports no offset — it never guesses silently.

Garbage in does not poison the state: a measurement whose offset or confidence is not finite is ignored (reason
``"measurement not finite"``), and a frame time that is not finite or runs backwards does not move the filter's
clock (the frame is folded in at the last time; counted in :attr:`OffsetFilter.time_errors`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cropline.offset.measure import OffsetMeasurement

TRACKING, COASTING, LOST = "tracking", "coasting", "lost"


@dataclass(frozen=True)
class FilterConfig:
    """Noise and state-machine parameters.

    Attributes:
        offset_process_mm: random-walk strength of the offset, mm per √s.
        heading_process_deg: random-walk strength of the heading, degrees per √s.
        offset_meas_mm, heading_meas_deg: measurement noise of a confidence-1 measurement; divided by
            ``max(confidence, 0.05)`` for weaker ones.
        gate_sigma: Mahalanobis gate (2 degrees of freedom).
        jump_fraction: reject a measurement this fraction of a row spacing or more from the prediction.
        max_coast_s: coast at most this long without an accepted measurement, then report lost.
        min_confidence: measurements below this confidence are ignored.
        acquire_confidence: a lost filter restarts only on a measurement at least this confident.
    """

    offset_process_mm: float = 60.0
    heading_process_deg: float = 4.0
    offset_meas_mm: float = 12.0
    heading_meas_deg: float = 0.4
    gate_sigma: float = 4.0
    jump_fraction: float = 0.4
    max_coast_s: float = 1.0
    min_confidence: float = 0.05
    acquire_confidence: float = 0.25


@dataclass(frozen=True)
class FilterOutput:
    """The filter after one frame. ``offset_mm``/``heading_deg`` are NaN when ``state == "lost"``."""

    state: str
    offset_mm: float
    heading_deg: float
    offset_std_mm: float
    confidence: float
    accepted: bool
    reason: str


class OffsetFilter:
    """Kalman filter over ``[offset_mm, heading_deg]`` with gating and lost-row detection."""

    def __init__(self, config: FilterConfig | None = None, *, row_spacing_mm: float = 600.0) -> None:
        self.config = config or FilterConfig()
        self.row_spacing_mm = row_spacing_mm
        self.x: np.ndarray | None = None
        self.p = np.eye(2)
        self.t_last: float | None = None
        self.t_last_update: float | None = None
        self.heading_known = False  # False while only heading-less (image-space) measurements came in
        self.time_errors = 0  # frames whose time was not finite or earlier than the previous frame's

    @property
    def state(self) -> str:
        if self.x is None:
            return LOST
        return TRACKING if self.t_last_update == self.t_last else COASTING

    def reset(self) -> None:
        self.x, self.t_last, self.t_last_update = None, None, None
        self.heading_known = False

    def predict(self, t_s: float, speed_mps: float | None) -> None:
        if self.x is None or self.t_last is None:
            self.t_last = t_s
            return
        dt = max(t_s - self.t_last, 0.0)
        cfg = self.config
        v_mm = (speed_mps or 0.0) * 1000.0
        f = np.array([[1.0, v_mm * dt * math.pi / 180.0], [0.0, 1.0]])  # d' = d + V·dt·ψ (small ψ, ψ in deg)
        self.x = f @ self.x
        q = np.diag([cfg.offset_process_mm**2 * dt, cfg.heading_process_deg**2 * dt])
        self.p = f @ self.p @ f.T + q
        self.t_last = t_s

    def predicted(self) -> tuple[float, float] | None:
        """``(offset_mm, heading_deg)`` the filter expects now; ``None`` when lost."""
        return None if self.x is None else (float(self.x[0]), float(self.x[1]))

    def step(self, t_s: float, measurement: OffsetMeasurement | None, *, speed_mps: float | None = None,
             reason_if_none: str = "no measurement") -> FilterOutput:
        """Advance to time ``t_s`` and fold in one frame's measurement (or its absence)."""
        cfg = self.config
        if not math.isfinite(t_s) or (self.t_last is not None and t_s < self.t_last):
            self.time_errors += 1
            t_s = self.t_last if self.t_last is not None else 0.0
        if speed_mps is not None and not math.isfinite(speed_mps):
            speed_mps = None
        self.predict(t_s, speed_mps)
        reason = reason_if_none if measurement is None else "ok"
        accepted = False
        if measurement is not None and not (math.isfinite(measurement.offset_mm)
                                            and math.isfinite(measurement.confidence)):
            measurement, reason = None, "measurement not finite"
        if measurement is not None and measurement.confidence < cfg.min_confidence:
            measurement, reason = None, "low confidence"
        if measurement is not None:
            z = np.array([measurement.offset_mm, measurement.heading_deg])
            scale = 1.0 / max(measurement.confidence, 0.05)
            r = np.diag([(cfg.offset_meas_mm * scale) ** 2, (cfg.heading_meas_deg * scale) ** 2])
            if self.x is None:
                if measurement.confidence >= cfg.acquire_confidence:
                    self.x, self.p = np.where(np.isfinite(z), z, 0.0), r.copy()
                    self.t_last = self.t_last_update = t_s
                    accepted = True
                else:
                    reason = "too weak to acquire"
            else:
                # a measurement without a heading (image-space mode, no focal length) updates the offset only
                obs = np.isfinite(z)
                h = np.eye(2)[obs]
                innov = z[obs] - h @ self.x
                s = h @ self.p @ h.T + r[np.ix_(obs, obs)]
                d2 = float(innov @ np.linalg.solve(s, innov))
                if abs(innov[0]) >= cfg.jump_fraction * self.row_spacing_mm:
                    reason = "jump to a neighbouring row rejected"
                elif d2 > cfg.gate_sigma**2:
                    reason = f"outlier rejected ({math.sqrt(d2):.1f} sigma)"
                else:
                    k = self.p @ h.T @ np.linalg.inv(s)
                    self.x = self.x + k @ innov
                    self.p = (np.eye(2) - k @ h) @ self.p
                    self.t_last_update = t_s
                    accepted = True
        if accepted and math.isfinite(measurement.heading_deg):
            self.heading_known = True
        if self.x is not None and self.t_last_update is not None and t_s - self.t_last_update > cfg.max_coast_s:
            self.reset()
            self.t_last = t_s
            reason = f"row lost: no accepted measurement for more than {cfg.max_coast_s:g} s ({reason})"
        if self.x is None:
            return FilterOutput(LOST, math.nan, math.nan, math.nan, 0.0, False, reason)
        std = float(math.sqrt(self.p[0, 0]))
        conf = measurement.confidence if accepted and measurement is not None else 0.0
        if not accepted:
            # confidence decays over the coast so a consumer can ramp down before the hard "lost"
            age = t_s - (self.t_last_update or t_s)
            conf = max(0.0, 1.0 - age / cfg.max_coast_s) * 0.5
        heading = float(self.x[1]) if self.heading_known else math.nan
        return FilterOutput(self.state, float(self.x[0]), heading, std, float(conf), accepted, reason)
