"""Temporal filter for the offset: an adaptive IMM Kalman filter with gating, coasting and an explicit lost state.

State ``[offset_mm, heading_deg]`` of the implement relative to the target row. No single motion model fits every
drive (a tractor holding its line, one drifting across the row, one entering a bend, a renderer or a field that
wanders differently from the one the noise was tuned on), so a small bank runs in parallel and is mixed by each
model's likelihood of the measurements (Interacting Multiple Models, Blom & Bar-Shalom 1988):

* ``still`` — offset and heading held (``F = I``), the nominal process noise. All the models share that noise
  (``still_factor`` 1) so that their likelihoods compare their *means*: with a quarter of the variance for
  ``still`` the bank favoured it for its small covariance whatever its bias, and an implement 1.5 m behind the
  origin fell 5 mm behind the truth on a rendered drive (worse than raw);
* ``lateral_rate`` — the offset drifts with the heading, ``d' = d + V·Δt·ψ`` (the previous filter's model);
* ``curvature`` — as ``lateral_rate``, and the rows bend under an unsteered tractor: ``ψ' = ψ − κ·V·Δt``,
  ``d' −= ½·κ·(V·Δt)²``, with ``κ`` from the curvature tracker;
* ``turn`` — as ``lateral_rate``, with the tractor turning at its recent yaw rate ``ψ̇`` (smoothed from the
  filtered heading): ``ψ' = ψ + ψ̇·Δt`` and an implement ``L`` ahead of the tractor origin (negative behind,
  ``lever_arm_mm``) swings sideways by ``L·ψ̇·Δt``. Without it a filter lags an implement 1.5 m behind the
  origin by the swing (5 mm at 5 km/h on a rendered S-bend: worse than raw);
* ``pass_through`` — a random walk of ``pass_through_factor`` times the nominal strength (``F = I``): the
  filter's output follows the measurement closely. It is what keeps the filter from ever lagging far behind a manoeuvre the other
  models do not expect (the filtered offset worse than the raw one).

The measurement noise is estimated online from the innovations (Mehra 1970: ``R ≈ E[ν νᵀ] − H P⁻ Hᵀ``, averaged
with a forgetting factor), as a scale on the nominal ``offset_meas_mm``/``heading_meas_deg`` of each component,
bounded to ``[adapt_min, adapt_max]``; the measurement's confidence still divides the noise per frame. The
floor ``adapt_min = 0.5`` is a compromise measured both ways: the per-frame errors of a row fit are correlated in
time (the same plants stay in view for many frames), so their innovations understate the noise that matters and a
much smaller ``R`` only makes the filter follow them (``adapt_min`` 0.3: 0.2–1.0 mm RMS lost on rendered drives
against the floor 0.5); a floor of 1 (no lowering) left the filter 0.3–0.7 mm behind the raw offset on synthetic
drives whose measurements are 6–12× more precise than nominal. Noisier measurements than nominal raise ``R`` up to
``adapt_max``. (The
Sage–Husa form from the post-update residuals was tried first: a filter that follows the measurement makes small
residuals, which shrink ``R``, which makes it follow more; on rendered drives it lost up to 2.5 mm RMS.) Curvature (``κ``, 1/m) has its own random-walk
tracker fed by each frame's own curvature estimate; :meth:`OffsetFilter.curvature_prior` gives the row fit its
prediction, and the output reports it (``curvature_1pm``) for delay compensation along the curve.

Without the speed the heading cannot move the offset and ``lateral_rate``/``curvature`` reduce to random walks.

Measurements are gated: one more than ``gate_sigma`` standard deviations away from every model's prediction (the
union of the models' validation regions), or farther than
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


MODELS = ("still", "lateral_rate", "curvature", "turn", "pass_through")


@dataclass(frozen=True)
class FilterConfig:
    """Noise and state-machine parameters.

    Attributes:
        offset_process_mm: random-walk strength of the offset, mm per √s (the ``lateral_rate`` model's).
        heading_process_deg: random-walk strength of the heading, degrees per √s.
        offset_meas_mm, heading_meas_deg: nominal measurement noise of a confidence-1 measurement; divided by
            ``max(confidence, 0.05)`` for weaker ones and scaled by the online estimate.
        gate_sigma: Mahalanobis gate (2 degrees of freedom).
        jump_fraction: reject a measurement this fraction of a row spacing or more from the prediction.
        max_coast_s: coast at most this long without an accepted measurement, then report lost.
        min_confidence: measurements below this confidence are ignored.
        acquire_confidence: a lost filter restarts only on a measurement at least this confident.
        adaptive: estimate the measurement noise online and mix the model bank; ``False``: the ``lateral_rate``
            model alone with the nominal noise (the previous filter).
        pass_through_factor: process noise (standard deviation) of the ``pass_through`` model, times the nominal.
        still_factor: process noise (standard deviation) of the ``still`` model, times the nominal.
        model_stay: probability that the motion model stays the same from one frame to the next (IMM).
        noise_forgetting: forgetting factor ``b`` of the measurement-noise estimate (0.9 … 0.99; memory
            ``1/(1 − b)`` frames).
        adapt_min, adapt_max: bounds of the measurement-noise scale (on the variance).
        curvature_process_1pm: random-walk strength of the curvature tracker, 1/m per √m travelled (a field's
            rows bend with the distance, not the time; an S-curve of 300 mm over 60 m changes its curvature by
            3·10⁻⁴ /m per m). Without a speed, 0.3 m/s is assumed.
        curvature_correlation_mm: frames closer than this in distance travelled see mostly the same plants: the
            tracker counts their curvature estimates as one (their variance scaled by this over the step).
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
    adaptive: bool = True
    pass_through_factor: float = 2.0
    still_factor: float = 1.0
    model_stay: float = 0.9
    noise_forgetting: float = 0.97
    adapt_min: float = 0.5
    adapt_max: float = 4.0
    curvature_process_1pm: float = 3e-4
    curvature_correlation_mm: float = 300.0


@dataclass(frozen=True)
class FilterOutput:
    """The filter after one frame. ``offset_mm``/``heading_deg`` are NaN when ``state == "lost"``.

    ``curvature_1pm``: the curvature tracker's estimate (1/m, NaN when unknown); ``model``: the most likely motion
    model (``""`` when lost or not adaptive).
    """

    state: str
    offset_mm: float
    heading_deg: float
    offset_std_mm: float
    confidence: float
    accepted: bool
    reason: str
    curvature_1pm: float = math.nan
    model: str = ""


class CurvatureTracker:
    """A random-walk Kalman filter over the rows' curvature (1/m) in distance travelled, fed each frame's own
    estimate and its error (inflated for frames that see mostly the same plants as the previous one)."""

    def __init__(self, process_1pm: float, correlation_mm: float = 300.0) -> None:
        self.process = process_1pm
        self.correlation_mm = correlation_mm
        self.k: float | None = None
        self.var = math.inf
        self.t: float | None = None
        self.step_mm = correlation_mm

    def reset(self) -> None:
        self.k, self.var, self.t = None, math.inf, None

    def predict(self, t_s: float, speed_mps: float | None = None) -> None:
        if self.t is not None and t_s > self.t:
            v = speed_mps if speed_mps is not None and speed_mps > 0 else 0.3
            self.step_mm = v * 1000.0 * (t_s - self.t)
            if self.k is not None:
                self.var += self.process**2 * self.step_mm / 1000.0
        self.t = t_s

    def update(self, k_1pm: float, std_1pm: float) -> None:
        if not (math.isfinite(k_1pm) and math.isfinite(std_1pm) and std_1pm > 0):
            return
        r = std_1pm**2 * max(1.0, self.correlation_mm / max(self.step_mm, 1e-6))
        if self.k is None:
            self.k, self.var = k_1pm, r
            return
        gain = self.var / (self.var + r)
        self.k += gain * (k_1pm - self.k)
        self.var *= 1 - gain

    def estimate(self) -> tuple[float, float] | None:
        return None if self.k is None else (self.k, math.sqrt(self.var))


def _model_transition(t_s_dt: float, v_mm: float, kappa_per_mm: float, cfg: FilterConfig,
                      yaw_rate_dps: float = 0.0, lever_arm_mm: float = 0.0
                      ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``(F, u, Q)`` of each model in :data:`MODELS` for one step: ``x' = F x + u``, noise ``Q``."""
    dt = t_s_dt
    step = v_mm * dt
    q_nom = np.diag([cfg.offset_process_mm**2 * dt, cfg.heading_process_deg**2 * dt])
    eye = np.eye(2)
    rate = np.array([[1.0, step * math.pi / 180.0], [0.0, 1.0]])  # d' = d + V·dt·ψ (small ψ, ψ in degrees)
    zero = np.zeros(2)
    bend = np.array([-0.5 * kappa_per_mm * step * step, -math.degrees(kappa_per_mm * step)])
    turn_rad = math.radians(yaw_rate_dps * dt)
    turn = np.array([(0.5 * step + lever_arm_mm) * turn_rad, yaw_rate_dps * dt])
    return [(eye, zero, cfg.still_factor**2 * q_nom), (rate, zero, q_nom), (rate, bend, q_nom),
            (rate, turn, q_nom), (eye, zero, cfg.pass_through_factor**2 * q_nom)]


class OffsetFilter:
    """Adaptive IMM Kalman filter over ``[offset_mm, heading_deg]`` with gating and lost-row detection."""

    def __init__(self, config: FilterConfig | None = None, *, row_spacing_mm: float = 600.0,
                 lever_arm_mm: float = 0.0) -> None:
        """``lever_arm_mm``: the implement's forward position in the tractor frame (negative behind the origin),
        for the ``turn`` model's swing."""
        self.config = config or FilterConfig()
        self.row_spacing_mm = row_spacing_mm
        self.lever_arm_mm = float(lever_arm_mm) if math.isfinite(lever_arm_mm) else 0.0
        self.x: np.ndarray | None = None
        self.p = np.eye(2)
        self.t_last: float | None = None
        self.t_last_update: float | None = None
        self.heading_known = False  # False while only heading-less (image-space) measurements came in
        self.time_errors = 0  # frames whose time was not finite or earlier than the previous frame's
        self._nominal_r_unit = np.ones(2)
        self.curvature = CurvatureTracker(self.config.curvature_process_1pm, self.config.curvature_correlation_mm)
        self._reset_bank()

    def _reset_bank(self) -> None:
        n = len(MODELS) if self.config.adaptive else 1
        self.mu = np.full(n, 1.0 / n)  # model probabilities
        self.xs: list[np.ndarray] = []
        self.ps: list[np.ndarray] = []
        self.yaw_rate_dps = 0.0  # smoothed rate of the filtered heading (the turn model)
        self._last_heading: tuple[float, float] | None = None  # (t, heading) at the last accepted update
        self.noise_scale = np.ones(2)  # innovation-based estimate of R / R_nominal, per component
        self._noise_updates = 0
        self._nu2 = np.zeros(2)  # running means (forgetting) of the normalised squared innovation and of H P⁻ Hᵀ
        self._hph = np.zeros(2)

    @property
    def state(self) -> str:
        if self.x is None:
            return LOST
        return TRACKING if self.t_last_update == self.t_last else COASTING

    def reset(self) -> None:
        self.x, self.t_last, self.t_last_update = None, None, None
        self.heading_known = False
        self.curvature.reset()
        self._reset_bank()

    def _combine(self) -> None:
        """The bank's combined estimate and its covariance (spread of the models included)."""
        x = sum(m * xi for m, xi in zip(self.mu, self.xs, strict=True))
        p = sum(m * (pi + np.outer(xi - x, xi - x)) for m, xi, pi in zip(self.mu, self.xs, self.ps, strict=True))
        self.x, self.p = np.asarray(x, dtype=np.float64), np.asarray(p, dtype=np.float64)

    def predict(self, t_s: float, speed_mps: float | None) -> None:
        if self.x is None or self.t_last is None:
            self.t_last = t_s
            return
        dt = max(t_s - self.t_last, 0.0)
        cfg = self.config
        self.curvature.predict(t_s, speed_mps)
        est = self.curvature.estimate()
        kappa = est[0] / 1000.0 if est is not None else 0.0
        models = _model_transition(dt, (speed_mps or 0.0) * 1000.0, kappa, cfg, self.yaw_rate_dps,
                                   self.lever_arm_mm)
        if not cfg.adaptive:
            models = [models[1]]
        n = len(models)
        # IMM mixing: each model starts from a blend of all, weighted by the chance it switched from them
        if n > 1:
            stay = cfg.model_stay
            trans = np.full((n, n), (1 - stay) / (n - 1))
            np.fill_diagonal(trans, stay)
            c = trans.T @ self.mu
            mix = (trans * self.mu[:, None]) / np.maximum(c[None, :], 1e-300)
            xs0, ps0 = [], []
            for j in range(n):
                xj = sum(mix[i, j] * self.xs[i] for i in range(n))
                pj = sum(mix[i, j] * (self.ps[i] + np.outer(self.xs[i] - xj, self.xs[i] - xj)) for i in range(n))
                xs0.append(xj)
                ps0.append(pj)
            self.mu = c
        else:
            xs0, ps0 = self.xs, self.ps
        self.xs = [f @ x + u for (f, u, _), x in zip(models, xs0, strict=True)]
        self.ps = [f @ p @ f.T + q for (f, _, q), p in zip(models, ps0, strict=True)]
        self._combine()
        self.t_last = t_s

    def predicted(self) -> tuple[float, float] | None:
        """``(offset_mm, heading_deg)`` the filter expects now; ``None`` when lost."""
        return None if self.x is None else (float(self.x[0]), float(self.x[1]))

    def curvature_prior(self) -> tuple[float, float] | None:
        """``(κ, σ)`` in 1/m that the curvature tracker expects now (for the row fit); ``None`` when unknown."""
        return self.curvature.estimate() if self.x is not None else None

    def _nominal_r(self, confidence: float) -> np.ndarray:
        cfg = self.config
        scale = 1.0 / max(confidence, 0.05)
        return np.array([(cfg.offset_meas_mm * scale) ** 2, (cfg.heading_meas_deg * scale) ** 2])

    def _track_yaw_rate(self, t_s: float, smoothing: float = 0.3) -> None:
        """Exponentially smoothed rate of the filtered heading between accepted updates (deg/s)."""
        if not (self.heading_known and math.isfinite(self.x[1])):
            return
        if self._last_heading is not None and t_s > self._last_heading[0]:
            rate = (float(self.x[1]) - self._last_heading[1]) / (t_s - self._last_heading[0])
            self.yaw_rate_dps += smoothing * (float(np.clip(rate, -30.0, 30.0)) - self.yaw_rate_dps)
        self._last_heading = (t_s, float(self.x[1]))

    def _adapt_noise(self, z: np.ndarray, obs: np.ndarray) -> None:
        """Innovation-based measurement-noise estimate (per component, as a scale on the nominal)."""
        cfg = self.config
        b = cfg.noise_forgetting
        self._noise_updates += 1
        d = (1 - b) / (1 - b ** (self._noise_updates + 1))
        base = np.maximum(self._nominal_r_unit, 1e-12)
        nu = np.where(obs, np.nan_to_num(z) - self.x, 0.0)
        self._nu2 = np.where(obs, (1 - d) * self._nu2 + d * nu**2 / base, self._nu2)
        self._hph = np.where(obs, (1 - d) * self._hph + d * np.diag(self.p) / base, self._hph)
        if self._noise_updates >= 5:  # a few frames before the estimate means anything
            self.noise_scale = np.where(obs, np.clip(self._nu2 - self._hph, cfg.adapt_min, cfg.adapt_max),
                                        self.noise_scale)

    def _update(self, z: np.ndarray, obs: np.ndarray, r_diag: np.ndarray) -> None:
        """Fold an accepted measurement into every model and re-weight the models."""
        h = np.eye(2)[obs]
        r = np.diag(r_diag[obs])
        like = np.empty(len(self.xs))
        for j, (xj, pj) in enumerate(zip(self.xs, self.ps, strict=True)):
            innov = z[obs] - h @ xj
            s = h @ pj @ h.T + r
            k = pj @ h.T @ np.linalg.inv(s)
            self.xs[j] = xj + k @ innov
            self.ps[j] = (np.eye(2) - k @ h) @ pj
            d2 = float(innov @ np.linalg.solve(s, innov))
            like[j] = math.exp(-0.5 * min(d2, 700.0)) / math.sqrt(max(np.linalg.det(2 * math.pi * s), 1e-300))
        if len(self.xs) > 1:
            mu = self.mu * like
            self.mu = mu / mu.sum() if mu.sum() > 0 and np.all(np.isfinite(mu)) else np.full(len(mu), 1 / len(mu))
        self._combine()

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
            nominal = self._nominal_r(measurement.confidence)
            self._nominal_r_unit = nominal
            r_diag = nominal * self.noise_scale
            if self.x is None:
                if measurement.confidence >= cfg.acquire_confidence:
                    x0 = np.where(np.isfinite(z), z, 0.0)
                    self.xs = [x0.copy() for _ in self.mu]
                    self.ps = [np.diag(nominal) for _ in self.mu]
                    self._combine()
                    self.t_last = self.t_last_update = t_s
                    accepted = True
                else:
                    reason = "too weak to acquire"
            else:
                # a measurement without a heading (image-space mode, no focal length) updates the offset only
                obs = np.isfinite(z)
                h = np.eye(2)[obs]
                innov = z[obs] - h @ self.x
                # the gate is the union of the models' validation regions: a manoeuvre that only the
                # pass-through model expects is still a measurement, not an outlier
                d2 = min(float((z[obs] - h @ xj) @ np.linalg.solve(h @ pj @ h.T + np.diag(r_diag[obs]),
                                                                   z[obs] - h @ xj))
                         for xj, pj in zip(self.xs, self.ps, strict=True))
                if abs(innov[0]) >= cfg.jump_fraction * self.row_spacing_mm:
                    reason = "jump to a neighbouring row rejected"
                elif d2 > cfg.gate_sigma**2:
                    reason = f"outlier rejected ({math.sqrt(d2):.1f} sigma)"
                else:
                    if cfg.adaptive:
                        self._adapt_noise(z, obs)
                        r_diag = nominal * self.noise_scale
                    self._update(z, obs, r_diag)
                    self._track_yaw_rate(t_s)
                    self.t_last_update = t_s
                    accepted = True
            if accepted:
                self.curvature.predict(t_s, speed_mps)
                self.curvature.update(getattr(measurement, "curvature_data_1pm", math.nan),
                                      getattr(measurement, "curvature_data_std_1pm", math.nan))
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
        est = self.curvature.estimate()
        model = MODELS[int(np.argmax(self.mu))] if cfg.adaptive else ""
        return FilterOutput(self.state, float(self.x[0]), heading, std, float(conf), accepted, reason,
                            est[0] if est is not None else math.nan, model)
