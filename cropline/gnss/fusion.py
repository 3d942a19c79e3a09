"""Blend the vision offset with the GNSS cross-track error, so that the loop survives the camera losing the row.

The two measure different things. Vision measures the implement against the *row it sees*; GNSS measures it
against the *planned A-B line*. They differ by where the row really is relative to the line — a bias that changes
slowly along the field (planter drift when the rows were sown, an A-B line set a few cm off). A two-state
Kalman filter in time keeps both:

- ``o`` (mm): the implement's offset from the row (what the loop needs; positive = right of the row);
- ``b`` (mm): row minus line, so that GNSS measures ``xte = o + b``;
- process: ``o`` is a random walk of ``offset_process`` mm²/s (the tractor wanders), ``b`` of ``bias_process``
  mm²/s (the row's own drift from the line, much slower);
- vision measures ``o`` (noise ``vision_sigma_mm``), GNSS measures ``o + b`` (``gnss_sigma_mm``: an RTK receiver
  at ±2.5 cm is about 12 mm 1-σ); innovations beyond ``gate_sigma`` are rejected.

While both arrive, ``b`` is learned; when the row is lost, GNSS alone carries ``o`` with that bias, and the estimate
degrades only as fast as ``b`` may drift. With GNSS alone from the start (no vision yet), ``b`` is its prior (0:
the row is taken to lie on the line) and the result is the plain cross-track error. Use::

    fusion = OffsetFusion()
    fusion.update_gnss(t, xte_mm)           # each fix
    fusion.update_vision(t, offset_mm)      # each frame with a row (the offset for the implement's position now)
    est = fusion.estimate(t)                # FusedOffset: offset_mm, sigma_mm, bias_mm, flags for OffsetMessage
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cropline.control.protocol import OffsetFlags


@dataclass(frozen=True)
class FusionConfig:
    """Noise model (mm, s).

    Attributes:
        vision_sigma_mm: 1-σ of one vision offset.
        gnss_sigma_mm: 1-σ of one GNSS cross-track error (R60 RTK: ±2.5 cm → about 12 mm).
        offset_process: random-walk intensity of the offset, mm²/s.
        bias_process: random-walk intensity of the row-vs-line bias, mm²/s.
        initial_bias_sigma_mm: prior spread of the bias (how far the row may be from the A-B line).
        gate_sigma: reject innovations beyond this many standard deviations.
        stale_s: a source not heard from for this long is not reported in the flags.
    """

    vision_sigma_mm: float = 5.0
    gnss_sigma_mm: float = 12.0
    offset_process: float = 100.0
    bias_process: float = 1.0
    initial_bias_sigma_mm: float = 100.0
    gate_sigma: float = 5.0
    stale_s: float = 1.0


@dataclass(frozen=True)
class FusedOffset:
    """The blended estimate at one time.

    Attributes:
        offset_mm: implement offset from the row, mm (positive = right); NaN before any measurement.
        sigma_mm: its 1-σ uncertainty.
        bias_mm: current estimate of row minus A-B line.
        vision_age_s, gnss_age_s: time since each source last contributed (inf: never).
        flags: ``SOURCE_FUSED`` when both are fresh, ``SOURCE_GNSS`` when only GNSS is, nothing for vision only.
    """

    offset_mm: float
    sigma_mm: float
    bias_mm: float
    vision_age_s: float
    gnss_age_s: float
    flags: OffsetFlags


class OffsetFusion:
    """See the module docstring; call the updates in time order (older measurements are ignored)."""

    def __init__(self, config: FusionConfig | None = None) -> None:
        self.config = config or FusionConfig()
        c = self.config
        self.t: float | None = None
        self.o, self.b = 0.0, 0.0
        self.p_oo, self.p_ob, self.p_bb = 1e8, 0.0, c.initial_bias_sigma_mm**2
        self.last_vision_s = -math.inf
        self.last_gnss_s = -math.inf
        self.rejected = 0
        self._any = False

    def _predict(self, t: float) -> bool:
        if self.t is None:
            self.t = t
            return True
        dt = t - self.t
        if dt < 0:
            return False
        c = self.config
        self.p_oo += c.offset_process * dt
        self.p_bb += c.bias_process * dt
        self.t = t
        return True

    def _update(self, z: float, h_o: float, h_b: float, r: float) -> bool:
        innov = z - (h_o * self.o + h_b * self.b)
        ph_o = self.p_oo * h_o + self.p_ob * h_b
        ph_b = self.p_ob * h_o + self.p_bb * h_b
        s = h_o * ph_o + h_b * ph_b + r
        if self._any and innov * innov > self.config.gate_sigma**2 * s:
            self.rejected += 1
            return False
        k_o, k_b = ph_o / s, ph_b / s
        self.o += k_o * innov
        self.b += k_b * innov
        self.p_oo, self.p_ob, self.p_bb = self.p_oo - k_o * ph_o, self.p_ob - k_o * ph_b, self.p_bb - k_b * ph_b
        self._any = True
        return True

    def update_vision(self, t: float, offset_mm: float, sigma_mm: float | None = None) -> bool:
        """A vision offset at time ``t`` (s); False if skipped (NaN, out of order, or gated out)."""
        if not math.isfinite(offset_mm) or not self._predict(t):
            return False
        sigma = self.config.vision_sigma_mm if sigma_mm is None else sigma_mm
        ok = self._update(offset_mm, 1.0, 0.0, sigma * sigma)
        if ok:
            self.last_vision_s = t
        return ok

    def update_gnss(self, t: float, xte_mm: float, sigma_mm: float | None = None) -> bool:
        """A GNSS cross-track error at time ``t`` (s); False if skipped."""
        if not math.isfinite(xte_mm) or not self._predict(t):
            return False
        sigma = self.config.gnss_sigma_mm if sigma_mm is None else sigma_mm
        ok = self._update(xte_mm, 1.0, 1.0, sigma * sigma)
        if ok:
            self.last_gnss_s = t
        return ok

    def estimate(self, t: float) -> FusedOffset:
        """The estimate extrapolated to ``t`` (no state change)."""
        c = self.config
        if not self._any or self.t is None:
            return FusedOffset(math.nan, math.inf, self.b, math.inf, math.inf, OffsetFlags(0))
        dt = max(t - self.t, 0.0)
        sigma = math.sqrt(self.p_oo + c.offset_process * dt)
        v_age, g_age = t - self.last_vision_s, t - self.last_gnss_s
        flags = OffsetFlags(0)
        if g_age <= c.stale_s:
            flags = OffsetFlags.SOURCE_FUSED if v_age <= c.stale_s else OffsetFlags.SOURCE_GNSS
        return FusedOffset(offset_mm=self.o, sigma_mm=sigma, bias_mm=self.b, vision_age_s=v_age, gnss_age_s=g_age,
                           flags=flags)
