"""A Kalman filter for the implement's offset *now*, from the camera's offset ahead and the row's heading.

Why another estimator next to :class:`~cropline.control.delay.OffsetScheduler`: scheduling by ground (Eq. 12) is
exact only if the tractor keeps its heading while it drives the look-ahead ``D`` (6.3 m on the paper's rig). A
tractor that yaws by a few tenths of a degree moves its hitch sideways by more than the offset noise meanwhile, and
nothing seen ``D`` ago knows about it. The camera does see the tractor's heading relative to the row, though, and
for a straight row (planted rows are straight over a few metres) the row line through the view, extended back
to the implement, says where the implement is *now*::

    offset_now = offset_at_D − D · tan(heading)        (heading: the tractor's, relative to the row, + = right)

:class:`OffsetTracker` filters that with a two-state Kalman filter in the distance travelled ``s`` (m):

- state ``y`` (mm): the implement's offset from the row with the shifter centred; ``g = dy/ds`` (mm per m): how
  fast it changes, i.e. ``1000·tan ψ`` for a tractor heading ψ relative to the row;
- process: ``y ← y + g·Δs``; ``g`` is a random walk of intensity ``heading_process`` ((mm/m)²/m, the driver's
  steering wander) and ``y`` takes ``offset_process`` (mm²/m, row waviness and everything unmodelled);
- measurements per frame: ``offset_at_D = y + (D/1000)·g`` and ``1000·tan(heading) = g``, each with its noise;
  innovations beyond ``gate_sigma`` standard deviations (a wrong row) are ignored — but after ``reacquire_after``
  rejections in a row the filter restarts from the new measurements, since then it is the filter that is wrong
  (the implement was moved by hand, the row really jumped, the operator chose another row);
- the two measurement noises start at the configured values and are then estimated from the accepted innovations
  (``E[ν²] = HPHᵀ + R``, averaged over about ``adapt_frames`` frames), because the perception's noise grows with
  speed and vibration and a filter that trusts a noisy heading times a 6 m lever arm does more harm than good.

:meth:`OffsetTracker.predict` extrapolates to where the implement will be when the command acts (the pipeline
latency and link time ahead), which is the delay compensation of this scheme. Use::

    trk = OffsetTracker(lookahead_mm=6330.0)
    trk.update(odometer_m=odo_at_capture, offset_mm=m, heading_deg=h)
    offset_now = trk.predict(odometer_m=odo_when_it_acts)
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class TrackerConfig:
    """Noise model of :class:`OffsetTracker` (units: mm, m, degrees).

    Attributes:
        offset_noise_mm: standard deviation of one frame's offset at the look-ahead.
        heading_noise_deg: standard deviation of one frame's heading (tractor relative to the row).
        heading_process: random-walk intensity of ``g`` (mm/m)²/m; 6 ≈ heading wander of 0.2° rms over 4 m.
        offset_process: random-walk intensity of ``y``, mm²/m.
        gate_sigma: innovations beyond this many standard deviations are rejected as outliers.
        initial_sigma_mm, initial_sigma_mm_per_m: prior spread before the first frame.
        reacquire_after: consecutive rejected frames after which the filter restarts at the new measurement.
        adapt_frames: averaging length of the noise estimates, frames (0: keep the configured noises).
        min_noise_fraction: the estimated noises never fall below this fraction of the configured ones.
    """

    offset_noise_mm: float = 8.0
    heading_noise_deg: float = 0.15
    heading_process: float = 6.0
    offset_process: float = 1.0
    gate_sigma: float = 4.0
    initial_sigma_mm: float = 200.0
    initial_sigma_mm_per_m: float = 20.0
    reacquire_after: int = 5
    adapt_frames: int = 50
    min_noise_fraction: float = 0.25


class OffsetTracker:
    """See the module docstring. All state is plain floats: this runs once per frame on a small computer."""

    def __init__(self, lookahead_mm: float, config: TrackerConfig | None = None) -> None:
        self.lookahead_m = lookahead_mm / 1000.0
        self.config = config or TrackerConfig()
        c = self.config
        self.s_m: float | None = None
        self.y = 0.0
        self.g = 0.0
        self.p_yy, self.p_yg, self.p_gg = c.initial_sigma_mm**2, 0.0, c.initial_sigma_mm_per_m**2
        self.rejected = 0
        self.accepted = 0
        self.restarts = 0
        self._rejected_in_row = 0
        self.r_offset = c.offset_noise_mm**2  # current measurement variances (adapted)
        self.r_heading = (1000.0 * math.radians(c.heading_noise_deg)) ** 2

    def _adapt(self, r: float, innov: float, hph: float, r0: float) -> float:
        c = self.config
        if c.adapt_frames <= 0:
            return r
        a = 1.0 / c.adapt_frames
        sample = innov * innov - hph
        return max((1 - a) * r + a * sample, (c.min_noise_fraction**2) * r0)

    def _propagate(self, ds: float) -> tuple[float, float, float, float, float]:
        c = self.config
        y = self.y + self.g * ds
        p_yy = self.p_yy + 2 * ds * self.p_yg + ds * ds * self.p_gg + c.offset_process * ds
        p_yg = self.p_yg + ds * self.p_gg
        p_gg = self.p_gg + c.heading_process * ds
        return y, self.g, p_yy, p_yg, p_gg

    def update(self, *, odometer_m: float, offset_mm: float, heading_deg: float = math.nan) -> bool:
        """Fold in one frame captured at ``odometer_m``; returns False if it was skipped (NaN, late or an outlier).

        A NaN ``heading_deg`` uses the offset alone.
        """
        if not math.isfinite(offset_mm):
            return False
        if self.s_m is not None and odometer_m < self.s_m:
            return False  # an older frame overtaken by a newer one (latency jitter)
        ds = 0.0 if self.s_m is None else odometer_m - self.s_m
        y, g, p_yy, p_yg, p_gg = self._propagate(ds)
        c = self.config
        d = self.lookahead_m
        # measurement 1: offset_at_D = y + d·g
        r1 = self.r_offset
        innov = offset_mm - (y + d * g)
        hy, hg = 1.0, d
        hph = hy * hy * p_yy + 2 * hy * hg * p_yg + hg * hg * p_gg
        s = hph + r1
        if innov * innov > c.gate_sigma**2 * s and self.accepted > 0:
            self.rejected += 1
            self._rejected_in_row += 1
            if self._rejected_in_row < c.reacquire_after:
                self.s_m, self.y, self.g, self.p_yy, self.p_yg, self.p_gg = odometer_m, y, g, p_yy, p_yg, p_gg
                return False
            # restart: forget the state, keep the learned noise levels
            self.restarts += 1
            y, g = offset_mm, 0.0
            p_yy, p_yg, p_gg = c.initial_sigma_mm**2, 0.0, c.initial_sigma_mm_per_m**2
            innov = offset_mm - (y + d * g)
            hph = p_yy + 2 * d * p_yg + d * d * p_gg
            s = hph + r1
        self._rejected_in_row = 0
        if self.accepted > 0:
            self.r_offset = self._adapt(self.r_offset, innov, hph, c.offset_noise_mm**2)
        k_y = (hy * p_yy + hg * p_yg) / s
        k_g = (hy * p_yg + hg * p_gg) / s
        y, g = y + k_y * innov, g + k_g * innov
        a = hy * p_yy + hg * p_yg
        b = hy * p_yg + hg * p_gg
        p_yy, p_yg, p_gg = p_yy - k_y * a, p_yg - k_y * b, p_gg - k_g * b
        # measurement 2: 1000·tan(heading) = g (the protocol's heading: tractor relative to the row, + = right)
        if math.isfinite(heading_deg):
            z = 1000.0 * math.tan(math.radians(heading_deg))
            r2 = self.r_heading
            innov2 = z - g
            s2 = p_gg + r2
            if innov2 * innov2 <= c.gate_sigma**2 * s2:
                if self.accepted > 0:
                    self.r_heading = self._adapt(r2, innov2, p_gg, (1000.0 * math.radians(c.heading_noise_deg)) ** 2)
                k_y2, k_g2 = p_yg / s2, p_gg / s2
                y, g = y + k_y2 * innov2, g + k_g2 * innov2
                p_yy, p_yg, p_gg = p_yy - k_y2 * p_yg, p_yg - k_y2 * p_gg, p_gg - k_g2 * p_gg
        self.s_m, self.y, self.g, self.p_yy, self.p_yg, self.p_gg = odometer_m, y, g, p_yy, p_yg, p_gg
        self.accepted += 1
        return True

    def predict(self, *, odometer_m: float) -> float:
        """Offset (mm, shifter centred) expected with the implement at ``odometer_m``; NaN before the first frame."""
        if self.s_m is None:
            return math.nan
        return self.y + self.g * (odometer_m - self.s_m)

    @property
    def sigma_mm(self) -> float:
        return math.sqrt(max(self.p_yy, 0.0))


class MultiModelTracker:
    """Two or more :class:`OffsetTracker` s that differ only in ``heading_process``, weighted by how well each
    predicts the frames (a multiple-model filter with a probability floor, so that it can switch).

    Why: the right ``heading_process`` depends on the driving. A tractor that holds its line is best served by a
    small one (long memory: at 15 km/h the 6 m lever arm multiplies heading noise, and only averaging beats it); a
    tractor that yaws needs a large one. Each filter's predictive likelihood of the new offset picks the model.

    Args:
        lookahead_mm: ``D``.
        heading_processes: one ``heading_process`` per model.
        config: everything else (shared).
        floor: no model's weight falls below this, so a change of driving is followed within a few frames.
    """

    def __init__(self, lookahead_mm: float, heading_processes: tuple[float, ...] = (0.3, 20.0),
                 config: TrackerConfig | None = None, *, floor: float = 0.02) -> None:
        from dataclasses import replace

        base = config or TrackerConfig()
        self.models = [OffsetTracker(lookahead_mm, replace(base, heading_process=q)) for q in heading_processes]
        self.weights = [1.0 / len(self.models)] * len(self.models)
        self.floor = floor

    def update(self, *, odometer_m: float, offset_mm: float, heading_deg: float = math.nan) -> bool:
        """Update every model; reweight them by the likelihood of this frame's offset under each."""
        if not math.isfinite(offset_mm):
            return False
        likes = []
        for m in self.models:
            if m.s_m is None or odometer_m < m.s_m:
                likes.append(1.0)
                continue
            y, g, p_yy, p_yg, p_gg = m._propagate(odometer_m - m.s_m)
            d = m.lookahead_m
            s = p_yy + 2 * d * p_yg + d * d * p_gg + m.r_offset
            innov = offset_mm - (y + d * g)
            likes.append(math.exp(-0.5 * min(innov * innov / s, 50.0)) / math.sqrt(s))
        ok = any([m.update(odometer_m=odometer_m, offset_mm=offset_mm, heading_deg=heading_deg) for m in self.models])
        w = [wi * li for wi, li in zip(self.weights, likes, strict=True)]
        total = sum(w)
        if total > 0:
            w = [max(x / total, self.floor) for x in w]
            total = sum(w)
            self.weights = [x / total for x in w]
        return ok

    def predict(self, *, odometer_m: float) -> float:
        values = [m.predict(odometer_m=odometer_m) for m in self.models]
        if any(math.isnan(v) for v in values):
            return math.nan
        return sum(w * v for w, v in zip(self.weights, values, strict=True))
