"""Temporal filter for the offset: an adaptive IMM Kalman filter with gating, coasting and an explicit lost state.

The output is ``[offset_mm, heading_deg]`` of the implement relative to the target row.

**Motion model** (adaptive). The state is ``[d, ψ, c]``: the offset ``d`` (mm), the heading ``ψ`` relative to the
row at the implement (degrees) and ``c = dψ/ds``, how fast that heading turns per metre travelled (degrees per
metre: the tractor's steering relative to the row's own bend). Over a step of ``s = V·Δt``::

    ψ' = ψ + c·s,    d' = d + s·ψ̄ + L·(Δψ + κ·s),    c' = c + w

with ``ψ̄`` the heading over the step and ``L`` the implement's forward position (``lever_arm_mm``, negative
behind the tractor origin: it swings the other way when the tractor turns). The implement swings with the
tractor's yaw, which is the relative heading's change plus the row's own turn ``κ·s`` (``κ``: the curvature
tracker's estimate, shrunk towards the field prior; :meth:`OffsetFilter._row_turn`). ``c`` is a random walk in distance
(``steer_process_deg_per_m`` per √m, plus ``steer_time_deg_per_m`` per √s for steering at low speed), and ``d``,
``ψ`` get small random walks in time (``slip_process_mm``, ``heading_slip_deg``: what the kinematics leave out).
Row curvature needs no input: a bend turns the relative heading, which ``c`` follows. The previous filter let
``d`` and ``ψ`` wander as random walks (60 mm and 4° per √s): it could not tell a turning tractor from noise, so it
either followed the measurement or lagged behind a turn (filtered worse than raw on rendered drives). Without a
speed the kinematics say nothing; ``d`` and ``ψ`` are random walks of ``offset_process_mm`` and
``heading_process_deg``.

**Model bank** (Interacting Multiple Models, Blom & Bar-Shalom 1988), mixed by each model's likelihood of the
measurements:

* ``steady`` — the noise above, the measurement as the row fit says;
* ``line_doubt`` — the same motion, but a straight-line fit is doubted: its noise gets the curvature it may have
  left out (below). A far-looking camera's first frames on a 500 m bend took the line (40 mm off at an implement
  6 m behind the plants) and the filter then needed a second to believe the curve that followed; on straight rows
  the doubt only blurs good lines (and made the filter worse than raw on some rendered drives), so the likelihoods
  decide frame by frame;
* ``manoeuvre`` — ``manoeuvre_factor`` times the process noise: a sudden correction is followed, not averaged.

**Measurement noise.** A ground-plane measurement carries the row fit's own errors
(:func:`cropline.offset.measure.offset_covariance`): the offset at an implement behind the view is an extrapolation,
so its error is the slope's times the distance ``L_p`` from the points' centre — offset and heading errors are
anti-correlated (−0.9 … −0.99 on rendered drives: *most of the offset error at the implement is heading error*).
The filter uses the full 2×2 covariance, written in the basis where it is diagonal (the lateral position at the
points' centre, the slope), each part scaled by ``fit_noise_scale`` times an online factor. A straight line leaves
out whatever curvature the rows have: ``½·κ·L_p²`` on the offset and ``κ·L_p`` on the heading; ``line_doubt`` reads
a line measurement as off by that much, with ``κ`` the frame's own curvature estimate shrunk towards a field prior
``N(0, field_curvature_1pm²)`` (its mean corrects the measurement, its variance is added along that direction;
each model starts from the first measurement as it reads it). Measurements without the fit's covariance (image-space mode, synthetic
ones) use the nominal ``offset_meas_mm`` and ``heading_meas_deg`` divided by ``max(confidence, 0.05)``.

**Adaptation** (Mehra 1970). The online factor is ``E[ν νᵀ] − H P⁻ Hᵀ`` of the innovations, per component of that
diagonal basis, averaged with forgetting ``noise_forgetting`` and divided by the measurement's own variance;
bounded to ``fit_adapt`` (relative to ``fit_noise_scale``) or to ``[adapt_min, adapt_max]`` for the nominal noise.
The filter's own post-update residuals (Sage–Husa) are not used: a filter that follows the measurement makes small
residuals, which shrink ``R``, which makes it follow more (tried before: up to 2.5 mm RMS lost on rendered drives).
Colour in the measurement errors (the same plants stay in view for many frames) was tried as two augmented AR(1)
states, and the curvature a line leaves out as a persistent (Schmidt "consider") state: both lowered the mean error
a little and made the worst drives worse, so neither is used.

Curvature (``κ``, 1/m) has its own random-walk tracker fed by each frame's own curvature estimate;
:meth:`OffsetFilter.curvature_prior` gives the row fit its prediction, and the output reports it
(``curvature_1pm``) for delay compensation along the curve.

``FilterConfig(adaptive=False)`` is the previous fixed filter exactly: one Kalman filter over ``[d, ψ]``,
``d' = d + V·Δt·ψ``, random walks of ``offset_process_mm``/``heading_process_deg`` and the nominal noise.

Measurements are gated: one more than ``gate_sigma`` standard deviations away from every model's prediction (the
union of the models' validation regions), or farther than ``jump_fraction`` of a row spacing from the prediction
(a jump to the neighbouring row), is rejected. Without an accepted measurement the filter *coasts* on its
prediction for at most ``max_coast_s``, then declares the row **lost** and reports no offset — it never guesses
silently. It is lost sooner when the coasting heading leaves ``±max_heading_deg``, where no row fit looks.

Garbage in does not poison the state: a measurement whose offset or confidence is not finite is ignored (reason
``"measurement not finite"``), as is an offset beyond 1 km (``"measurement out of range"``); its other numbers
outside physical ranges count as not given (:func:`_sane`); a speed over 100 m/s counts as unknown; and a frame
time that is not finite or runs backwards does not move the filter's clock (the frame is folded in at the last
time; counted in :attr:`OffsetFilter.time_errors`). The coast limit is checked before each prediction, so one
step over a longer gap starts afresh instead of predicting across it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cropline.offset.measure import OffsetMeasurement

TRACKING, COASTING, LOST = "tracking", "coasting", "lost"

#: The adaptive filter's motion models (:attr:`FilterOutput.model` names the most likely one).
MODELS = ("steady", "line_doubt", "manoeuvre")
_RAD = math.pi / 180.0


@dataclass(frozen=True)
class FilterConfig:
    """Noise and state-machine parameters.

    Attributes:
        offset_process_mm: random-walk strength of the offset, mm per √s (the fixed filter's; the adaptive one's
            when the speed is unknown).
        heading_process_deg: random-walk strength of the heading, degrees per √s (as ``offset_process_mm``).
        offset_meas_mm, heading_meas_deg: nominal measurement noise of a confidence-1 measurement; divided by
            ``max(confidence, 0.05)`` for weaker ones (and scaled online in the adaptive filter). The adaptive
            filter uses them only for measurements that do not carry the row fit's covariance.
        gate_sigma: Mahalanobis gate (2 degrees of freedom).
        jump_fraction: reject a measurement this fraction of a row spacing or more from the prediction.
        max_coast_s: coast at most this long without an accepted measurement, then report lost.
        max_heading_deg: a coasting prediction whose heading relative to the rows goes beyond this is no track:
            the row is reported lost (the row fit searches headings up to ``RowFitConfig.max_heading_deg``, the
            same 20° by default, so such a prediction cannot be confirmed by anything the fit finds). Coasting on
            a steering rate taken from weak measurements ran a rendered drive's heading to −35° in 0.8 s; the fit,
            told to look there, then put the target on the next row.
        min_confidence: measurements below this confidence are ignored.
        acquire_confidence: a lost filter restarts only on a measurement at least this confident.
        adaptive: the IMM over ``[d, ψ, c]`` with the fit's measurement noise scaled online; ``False``: the
            previous fixed filter.
        model_stay: probability that the motion model stays the same from one frame to the next (IMM).
        noise_forgetting: forgetting factor ``b`` of the measurement-noise estimate (memory ``1/(1 − b)`` frames).
        adapt_min, adapt_max: bounds of the online scale of the nominal measurement noise (on the variance).
        steer_process_deg_per_m: random walk of ``c`` (deg/m) per √m travelled.
        steer_time_deg_per_m: random walk of ``c`` per √s (steering while slow).
        slip_process_mm, heading_slip_deg: random walks of ``d`` (mm/√s) and ``ψ`` (deg/√s) with a known speed.
        steer_initial_deg_per_m: prior standard deviation of ``c`` when the filter starts.
        manoeuvre_factor: the ``manoeuvre`` model's process noise (standard deviation), times the ``steady`` one's.
        manoeuvre_factor_no_speed: the same without a speed, where the ``steady`` model is already a random walk
            of the nominal strength (the previous bank's pass-through factor).
        fit_noise_scale: the row fit's error variances (lateral at the points' centre, slope) times this.
        fit_adapt: bounds of the online factor on ``fit_noise_scale``.
        field_curvature_1pm: prior standard deviation of a field's row curvature (1/m; 0.002 is a 500 m radius),
            for what a straight line leaves out.
        curvature_process_1pm: random-walk strength of the curvature tracker, 1/m per √m travelled (a field's
            rows bend with the distance, not the time; an S-curve of 300 mm over 60 m changes its curvature by
            3·10⁻⁴ /m per m). Without a speed, 0.3 m/s is assumed.
        curvature_correlation_mm: frames closer than this in distance travelled see mostly the same plants: the
            tracker counts their curvature estimates as one (their variance scaled by this over the step).
        max_curvature_1pm: a frame's curvature estimate beyond this (1/m) is not fed to the curvature tracker: the
            row fit does not believe one (``RowFitConfig.max_curvature_1pm``, the same 50 m radius by default).
        error_correlation_mm: frames closer than this in distance travelled see mostly the same plants, so their
            errors are mostly one error; the stated offset error counts them as one (:meth:`OffsetFilter.stated_std_mm`;
            0 turns that off). The estimate itself is unchanged.
        systematic_offset_mm: the offset error that every frame of a drive shares (the camera's mount, the
            ground plane's tilt, the plant point's height and the field's own look err alike in all of them), added
            in variance to the stated error: no count of frames reduces it, and no statistic inside one drive shows
            it. The default is the RMS of the settled per-drive biases on the look sweep's seed-3 drives that
            work (5.1 mm over 60; docs/rows.md). 0 turns it off; the estimate is unchanged.
        challenge_count, challenge_fraction, challenge_confidence: this many measurements in a row, each at least
            ``challenge_confidence``, that the track rejected (gate or jump) but that agree with each other
            (successive offsets within ``challenge_fraction`` of a row spacing and within the gate of their own
            noise) drop the track: the row is reported lost, and the next fit, told nothing, may start a new one.
            A track that any measurement confirms in between is never challenged. Without this a track started
            on weak frames coasted on their lateral rate, rejected a second of consistent measurements of the true
            row (18–30σ, then "jump") and drifted into the gate of the neighbouring row, which it kept (a V1 drive
            of the look sweep: 87 frames acted on 600 mm off). Dropped, not restarted on the newest measurement:
            that fit was told to look near the track, and twice its row was the track's neighbour. Replacing a
            track asks for more than starting one (``acquire_confidence``): on the look sweep's 152 drives the
            restarts at 0.70–0.90 went to the true row, those at 0.32–0.51 to phantoms of tiny V1 plants (a row
            set seen 14° askew, or the next row); see ``docs/rows.md``.

    The adaptive filter's parameters were chosen on the rendered drives of two cameras (the paper's D435 and
    ``benchmarks/cameras/tune_c_1024x576.yaml``), see ``benchmarks/rows_curved.py``.
    """

    offset_process_mm: float = 60.0
    heading_process_deg: float = 4.0
    offset_meas_mm: float = 12.0
    heading_meas_deg: float = 0.4
    gate_sigma: float = 4.0
    jump_fraction: float = 0.4
    max_coast_s: float = 1.0
    max_heading_deg: float = 20.0
    min_confidence: float = 0.05
    acquire_confidence: float = 0.25
    adaptive: bool = True
    model_stay: float = 0.8
    noise_forgetting: float = 0.97
    adapt_min: float = 0.5
    adapt_max: float = 4.0
    steer_process_deg_per_m: float = 10.0
    steer_time_deg_per_m: float = 1.0
    slip_process_mm: float = 5.0
    heading_slip_deg: float = 0.2
    steer_initial_deg_per_m: float = 2.0
    manoeuvre_factor: float = 4.0
    manoeuvre_factor_no_speed: float = 1.5
    fit_noise_scale: float = 2.0
    fit_adapt: tuple[float, float] = (0.25, 4.0)
    field_curvature_1pm: float = 0.002
    curvature_process_1pm: float = 3e-4
    curvature_correlation_mm: float = 300.0
    max_curvature_1pm: float = 0.02
    challenge_count: int = 3
    challenge_fraction: float = 0.1
    challenge_confidence: float = 0.6
    error_correlation_mm: float = 300.0
    systematic_offset_mm: float = 5.0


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

    def __init__(self, process_1pm: float, correlation_mm: float = 300.0, max_1pm: float = math.inf) -> None:
        self.process = process_1pm
        self.correlation_mm = correlation_mm
        self.max_1pm = max_1pm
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
        if not (math.isfinite(k_1pm) and math.isfinite(std_1pm) and std_1pm > 0) or abs(k_1pm) > self.max_1pm:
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


@dataclass(frozen=True)
class _Noise:
    """One measurement's noise: ``r`` (2×2, offset mm / heading deg), the lever ``lh`` (mm of offset per degree of
    slope error: the basis where ``r`` is diagonal) and the unscaled variances ``base`` in that basis."""

    r: np.ndarray
    lh: float
    base: np.ndarray
    fitted: bool
    r_doubt: np.ndarray | None = None
    shift: np.ndarray | None = None

    def of_model(self, j: int) -> np.ndarray:
        return self.r_doubt if (j == 1 and self.r_doubt is not None) else self.r

    def z_of_model(self, z: np.ndarray, j: int) -> np.ndarray:
        return z - self.shift if (j == 1 and self.shift is not None) else z


#: A measured offset farther than this (mm) from the row is no measurement (kilometres: overflow, not a field).
_MAX_OFFSET_MM = 1e6
#: A speed above this (m/s) is taken as unknown: the motion model would travel kilometres in a frame.
_MAX_SPEED_MPS = 100.0
#: The lever a fit's covariance implies (mm of offset per degree of slope error, ``ρ·σ_d/σ_ψ``: the distance from the
#: points' centre to the implement) is at most this: 50 m, beyond any camera's view plus any implement's distance.
_MAX_LEVER_MM_PER_DEG = 50_000.0 * math.pi / 180.0
#: Ranges outside which a measurement's other numbers are taken as not given (NaN: the filter then uses its
#: nominal noise, no heading, no curvature estimate) rather than let an extreme value overflow the filter.
_SANE = {"heading_deg": (-90.0, 90.0), "offset_std_mm": (1e-3, 1e6), "heading_std_deg": (1e-6, 90.0),
         "offset_heading_corr": (-1.0, 1.0), "curvature_data_1pm": (-1.0, 1.0),
         "curvature_data_std_1pm": (1e-9, 1e3)}


def _sane(m: OffsetMeasurement) -> OffsetMeasurement:
    """``m`` with every number outside its :data:`_SANE` range replaced by NaN, the confidence clipped to
    ``[0, 1]`` and a curvature beyond 1/m (a 1 m radius) by 0 (found by fuzzing: values like 1e300 or 1e-300 in
    these fields overflowed the filter or made its output non-finite). The same object when nothing is off."""
    changes = {name: math.nan for name, (lo, hi) in _SANE.items()
               if math.isfinite(v := getattr(m, name)) and not lo <= v <= hi}
    if not 0.0 <= m.confidence <= 1.0:
        changes["confidence"] = min(max(m.confidence, 0.0), 1.0)
    if not (math.isfinite(m.curvature_1pm) and abs(m.curvature_1pm) <= 1.0):
        changes["curvature_1pm"] = 0.0
    return replace(m, **changes) if changes else m


class OffsetFilter:
    """Adaptive IMM Kalman filter over ``[offset_mm, heading_deg]`` (and the steering ``c``) with gating and
    lost-row detection."""

    def __init__(self, config: FilterConfig | None = None, *, row_spacing_mm: float = 600.0,
                 lever_arm_mm: float = 0.0) -> None:
        """``lever_arm_mm``: the implement's forward position in the tractor frame (negative behind the origin):
        it swings sideways when the tractor turns."""
        self.config = config or FilterConfig()
        self.row_spacing_mm = row_spacing_mm
        self.lever_arm_mm = float(lever_arm_mm) if math.isfinite(lever_arm_mm) else 0.0
        self.dim = 3 if self.config.adaptive else 2
        self._h = np.eye(self.dim)[:2]
        self.x: np.ndarray | None = None
        self.p = np.eye(self.dim)
        self.t_last: float | None = None
        self.t_last_update: float | None = None
        self.heading_known = False  # False while only heading-less (image-space) measurements came in
        self._challenger: tuple[np.ndarray, np.ndarray, int] | None = None  # (z, noise r, count) rejected in a row
        self._frame_var = math.nan  # the last accepted measurement's own offset variance (the row fit's, mm²)
        self._step_mm = math.nan  # distance travelled over the last step (mm)
        self.time_errors = 0  # frames whose time was not finite or earlier than the previous frame's
        self.curvature = CurvatureTracker(self.config.curvature_process_1pm, self.config.curvature_correlation_mm,
                                          self.config.max_curvature_1pm)
        self._reset_bank()

    def _reset_bank(self) -> None:
        n = len(MODELS) if self.config.adaptive else 1
        self.mu = np.full(n, 1.0 / n)  # model probabilities
        self.xs = np.zeros((0, self.dim))  # (models, dim): each model's state
        self.ps = np.zeros((0, self.dim, self.dim))  # (models, dim, dim): and its covariance
        self.noise_scale = np.ones(2)  # innovation-based factor on the measurement noise, per component
        self._noise_updates = 0
        self._excess = np.zeros(2)  # running mean (forgetting) of (ν² − H P⁻ Hᵀ) / variance, per component

    @property
    def state(self) -> str:
        if self.x is None:
            return LOST
        return TRACKING if self.t_last_update == self.t_last else COASTING

    def reset(self) -> None:
        self.x, self.t_last, self.t_last_update = None, None, None
        self.heading_known = False
        self._challenger = None
        self.curvature.reset()
        self._reset_bank()

    def _combine(self) -> None:
        """The bank's combined estimate and its covariance (spread of the models included)."""
        if len(self.xs) == 1:
            self.x, self.p = self.xs[0].copy(), self.ps[0].copy()
            return
        self.x = self.mu @ self.xs
        dx = self.xs - self.x
        self.p = np.einsum("i,iab->ab", self.mu, self.ps) + (dx.T * self.mu) @ dx

    def _transitions(self, dt: float, speed_mps: float | None) -> tuple[np.ndarray, np.ndarray]:
        """``(F, Q)`` for one step: one kinematics ``F`` for every model, and each model's process noise ``Q``
        stacked ``(models, dim, dim)`` (they differ only there)."""
        cfg = self.config
        v = speed_mps if speed_mps is not None and speed_mps > 0 else 0.0
        step = v * 1000.0 * dt  # mm travelled
        if not cfg.adaptive:  # the previous filter: d' = d + V·Δt·ψ (ψ in degrees), random walks
            f = np.array([[1.0, step * math.pi / 180.0], [0.0, 1.0]])
            return f, np.diag([cfg.offset_process_mm**2 * dt, cfg.heading_process_deg**2 * dt])[None]
        s_m = step / 1000.0
        # ψ' = ψ + c·s;  d' = d + s·(ψ + ½c·s) + L·c·s  (radians of the degrees)
        f = np.array([[1.0, step * _RAD, _RAD * s_m * (0.5 * step + self.lever_arm_mm)],
                      [0.0, 1.0, s_m],
                      [0.0, 0.0, 1.0]])
        if v > 0:
            g = f[:, 2]  # how a change of c at the start of the step moves the state
            q = np.outer(g, g) * (cfg.steer_process_deg_per_m**2 * s_m + cfg.steer_time_deg_per_m**2 * dt)
            q += np.diag([cfg.slip_process_mm**2 * dt, cfg.heading_slip_deg**2 * dt, 0.0])
        else:
            q = np.diag([cfg.offset_process_mm**2 * dt, cfg.heading_process_deg**2 * dt,
                         cfg.steer_time_deg_per_m**2 * dt])
        factor = cfg.manoeuvre_factor if v > 0 else cfg.manoeuvre_factor_no_speed
        return f, np.stack((q, q, q * factor**2))

    def _row_turn(self, dt: float, speed_mps: float | None, qs: np.ndarray) -> np.ndarray:
        """How the rows' own bend moves the implement over one step (a control input for ``d``), with its
        uncertainty added to ``qs`` (in place).

        ``ψ`` is the heading relative to the row, so over a step ``s`` the tractor's yaw is ``Δψ + κ·s``: the row's
        tangent turns by ``κ·s`` under a tractor that follows it. The implement swings with the yaw, ``L·(Δψ + κ·s)``,
        not with ``Δψ`` alone: in a steady bend (``Δψ = 0``) an implement behind the origin runs at a relative
        heading ``−κ·L`` and its offset stays constant only with the ``L·κ·s`` term. Without it the prediction drifted
        by ``κ·L·s`` a step (2 mm a frame at 15 km/h, 15 fps, R 200 m, 1.5 m behind) and the filtered offset lagged
        by 2–4 mm on exact measurements. ``κ`` is the curvature tracker's, shrunk towards the field prior
        ``N(0, field_curvature_1pm²)``; its variance goes into the offset's process noise."""
        u = np.zeros(self.dim)
        v = speed_mps if speed_mps is not None and speed_mps > 0 else 0.0
        est = self.curvature.estimate()
        if not self.config.adaptive or v <= 0 or est is None or self.lever_arm_mm == 0.0:
            return u
        k, sd = est
        tau2 = self.config.field_curvature_1pm**2
        shrink = tau2 / (tau2 + sd * sd) if math.isfinite(sd) else 0.0
        arm = self.lever_arm_mm * v * dt  # mm of offset per 1/m of curvature (mm · m)
        u[0] = arm * k * shrink
        qs[:, 0, 0] += (arm * arm) * tau2 * (1.0 - shrink)
        return u

    def predict(self, t_s: float, speed_mps: float | None) -> None:
        if self.x is None or self.t_last is None:
            self.t_last = t_s
            return
        dt = max(t_s - self.t_last, 0.0)
        if dt > 0:
            self._step_mm = max(speed_mps, 0.0) * 1000.0 * dt if speed_mps is not None else math.nan
        self.curvature.predict(t_s, speed_mps)
        f, qs = self._transitions(dt, speed_mps)
        u = self._row_turn(dt, speed_mps, qs)
        n = len(qs)
        # IMM mixing: each model starts from a blend of all, weighted by the chance it switched from them
        if n > 1:
            stay = self.config.model_stay
            trans = np.full((n, n), (1 - stay) / (n - 1))
            np.fill_diagonal(trans, stay)
            c = trans.T @ self.mu
            mix = (trans * self.mu[:, None]) / np.maximum(c[None, :], 1e-300)  # (from i, to j)
            xs0 = mix.T @ self.xs
            d = self.xs[:, None, :] - xs0[None, :, :]  # (i, j, dim)
            ps0 = np.einsum("ij,iab->jab", mix, self.ps) + np.einsum("ij,ija,ijb->jab", mix, d, d)
            self.mu = c
        else:
            xs0, ps0 = self.xs, self.ps
        self.xs = xs0 @ f.T + u
        self.ps = f @ ps0 @ f.T + qs
        self._combine()
        self.t_last = t_s

    def predicted(self) -> tuple[float, float] | None:
        """``(offset_mm, heading_deg)`` the filter expects now; ``None`` when lost."""
        return None if self.x is None else (float(self.x[0]), float(self.x[1]))

    def stated_std_mm(self) -> float:
        """The offset's stated error (1σ, mm; ``FilterOutput.offset_std_mm``): the Kalman ``P``, inflated for frames
        that saw the same plants, up to one frame's own error.

        ``P`` assumes every frame's error is new. It is not: a frame ``s`` mm after the last sees mostly the same
        plants while ``s`` is well under ``error_correlation_mm``, and their scatter about the row, their
        leaves and the point height err alike in both. After ``N`` frames of memory ``P ≈ R/N``; when
        ``M = correlation/s`` of them are one error the variance is ``M·P``, capped at the last accepted fit's
        own variance (``OffsetMeasurement.offset_std_mm``²: the filter knows at least what one frame tells) and
        never below ``P``. A tractor standing still (``s = 0``) learns nothing from more frames of the
        same plants: its stated error is one frame's. Without a speed the distance is unknown and ``P`` stands.
        On the look sweep's 152 drives ``P`` alone put 55 % of the acted-on frames within 2σ of the truth (the
        median error 1.7σ); this puts 80 % there (0.97σ), and the estimates are identical to the bit.

        Added to that, in variance: ``systematic_offset_mm``, the error that all frames of a drive share and that
        no count of frames reduces (a drive that settles 9 mm off with a stated 2.3 mm is not rare on the sweep).
        With it, acted-on frames within 2σ go 62 → 91 % on the seed-3 sweep and 73 → 87 % on held-out seed 13."""
        var = float(self.p[0, 0])
        r, step = self._frame_var, self._step_mm
        if math.isfinite(r) and r > var and math.isfinite(step) and self.config.error_correlation_mm > 0:
            m = self.config.error_correlation_mm / step if step > 0 else math.inf
            var = max(var, min(var * max(m, 1.0), r))
        return math.sqrt(var + self.config.systematic_offset_mm ** 2)

    def curvature_prior(self) -> tuple[float, float] | None:
        """``(κ, σ)`` in 1/m that the curvature tracker expects now (for the row fit); ``None`` when unknown."""
        return self.curvature.estimate() if self.x is not None else None

    def _nominal_r(self, confidence: float) -> np.ndarray:
        cfg = self.config
        scale = 1.0 / max(confidence, 0.05)
        return np.array([(cfg.offset_meas_mm * scale) ** 2, (cfg.heading_meas_deg * scale) ** 2])

    def _noise(self, m: OffsetMeasurement) -> _Noise:
        """The measurement's noise (see the module docstring), with the current online factor."""
        cfg = self.config
        if not cfg.adaptive:
            return _Noise(np.diag(self._nominal_r(m.confidence)), 0.0, np.ones(2), False)
        o_std, h_std, rho = m.offset_std_mm, m.heading_std_deg, m.offset_heading_corr
        fitted = all(math.isfinite(v) for v in (o_std, h_std, rho)) and o_std > 0 and h_std > 0
        lh = rho * o_std / h_std if fitted else 0.0  # mm of offset per degree of slope error
        if abs(lh) > _MAX_LEVER_MM_PER_DEG:
            # a covariance that implies a lever of hundreds of metres is not a row fit's (found by Hypothesis: a
            # heading std of 1e-3° with an 8 mm offset std put line_doubt's curvature correction tens of metres off
            # and the filter there): the nominal noise instead
            fitted = False
        if fitted:
            var_s = h_std * h_std
            base = np.array([o_std * o_std * max(1.0 - rho * rho, 1e-6), var_s])
            scale = cfg.fit_noise_scale * self.noise_scale
        else:
            base, lh, scale = self._nominal_r(m.confidence), 0.0, self.noise_scale
        vc, vs = scale * base
        r = np.array([[vc + lh * lh * vs, lh * vs], [lh * vs, vs]])
        r_doubt = shift = None
        if fitted and m.curvature_1pm == 0.0 and lh != 0.0:
            mean_k, var_k = self._curvature_left_out(m)
            if var_k > 0:
                lever_m = lh / _RAD / 1000.0  # metres from the points' centre to the implement (negative: behind)
                j = np.array([500.0 * lever_m * lever_m, math.degrees(lever_m)])  # per 1/m of curvature
                r_doubt = r + np.outer(j, j) * var_k
                shift = j * mean_k
        return _Noise(r, lh, base, fitted, r_doubt, shift)

    def _curvature_left_out(self, m: OffsetMeasurement) -> tuple[float, float]:
        """``(mean, variance)`` (1/m, 1/m²) of the curvature that rows the fit took as straight may have: the
        frame's own curvature estimate shrunk towards the field prior ``N(0, field_curvature_1pm²)`` (the prior
        alone when the frame did not try a curve)."""
        tau2 = self.config.field_curvature_1pm**2
        k, sd = m.curvature_data_1pm, m.curvature_data_std_1pm
        if not (math.isfinite(k) and math.isfinite(sd) and sd > 0):
            return 0.0, tau2
        post_var = 1.0 / (1.0 / tau2 + 1.0 / (sd * sd))
        post = k / (sd * sd) * post_var
        return post, post_var

    def _adapt_noise(self, nu: np.ndarray, obs: np.ndarray, noise: _Noise) -> None:
        """Innovation-based factor on the measurement noise (Mehra): ``E[ν νᵀ] − H P⁻ Hᵀ`` over the measurement's
        own variance, in the basis where the fit's noise is diagonal (lateral at the points' centre, slope)."""
        cfg = self.config
        b = cfg.noise_forgetting
        self._noise_updates += 1
        d = (1 - b) / (1 - b ** (self._noise_updates + 1))
        t = np.array([[1.0, -noise.lh], [0.0, 1.0]])
        nu_t = t @ nu
        hp = t @ self.p[:2, :2] @ t.T
        if not obs[1]:  # no heading: the offset alone, in the offset's own terms
            nu_t[0], hp[0, 0] = nu[0], self.p[0, 0]
        e = (nu_t**2 - np.diag(hp)) / np.maximum(noise.base, 1e-12)
        self._excess = np.where(obs, (1 - d) * self._excess + d * e, self._excess)
        if self._noise_updates >= 5:  # a few frames before the estimate means anything
            if noise.fitted:
                lo, hi = cfg.fit_adapt
                est = self._excess / cfg.fit_noise_scale
            else:
                lo, hi = cfg.adapt_min, cfg.adapt_max
                est = self._excess
            self.noise_scale = np.where(obs, np.clip(est, lo, hi), self.noise_scale)

    def _innovations(self, z: np.ndarray, obs: np.ndarray, noise: _Noise
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every model's innovation ``(models, m)``, its covariance ``S`` ``(models, m, m)`` and ``P Hᵀ``
        ``(models, dim, m)``, for the observed components ``obs``: each model reads the measurement and its noise
        its own way (``line_doubt``'s differ)."""
        h = self._h[obs]
        n = len(self.xs)
        rr = np.stack([noise.of_model(j) for j in range(n)])[:, obs][:, :, obs]
        zz = np.stack([noise.z_of_model(z, j) for j in range(n)])[:, obs]
        pht = self.ps @ h.T
        return zz - self.xs @ h.T, h @ pht + rr, pht

    def _update(self, z: np.ndarray, obs: np.ndarray, noise: _Noise) -> None:
        """Fold an accepted measurement into every model and re-weight the models."""
        h = self._h[obs]
        n = len(self.xs)
        innov, s, pht = self._innovations(z, obs, noise)
        s_inv = np.linalg.inv(s)
        k = pht @ s_inv
        self.xs = self.xs + np.einsum("jam,jm->ja", k, innov)
        self.ps = self.ps - k @ (h @ self.ps)
        if n > 1:
            d2 = np.minimum(np.einsum("jm,jmk,jk->j", innov, s_inv, innov), 700.0)
            like = np.exp(-0.5 * d2) / np.sqrt(np.maximum(np.linalg.det(2 * math.pi * s), 1e-300))
            mu = self.mu * like
            self.mu = mu / mu.sum() if mu.sum() > 0 and np.all(np.isfinite(mu)) else np.full(len(mu), 1 / len(mu))
        self._combine()

    def _acquire(self, t_s: float, z: np.ndarray, noise: _Noise) -> None:
        """Start the track on one measurement (each model from the measurement as it reads it)."""
        cfg = self.config
        x0 = np.zeros(self.dim)
        x0[:2] = np.where(np.isfinite(z), z, 0.0)
        p0 = np.zeros((self.dim, self.dim))
        p0[:2, :2] = noise.r if noise.r_doubt is None else noise.r_doubt
        if not math.isfinite(z[1]):  # no heading yet: a wide prior, uncorrelated with the offset
            p0[0, 1] = p0[1, 0] = 0.0
            p0[1, 1] = max(p0[1, 1], cfg.heading_process_deg**2)
        if self.dim > 2:
            p0[2, 2] = cfg.steer_initial_deg_per_m**2
        self.xs = np.repeat(x0[None], len(self.mu), axis=0)
        for j in range(len(self.mu)):
            self.xs[j, :2] = np.where(np.isfinite(z), noise.z_of_model(z, j), 0.0)
        self.ps = np.repeat(p0[None], len(self.mu), axis=0)
        self._combine()
        self.t_last = self.t_last_update = t_s
        self._challenger = None

    def _challenge(self, z: np.ndarray, r: np.ndarray) -> bool:
        """Count a confident measurement the track rejected; ``True`` when ``challenge_count`` of them in a row
        agree with each other (see :class:`FilterConfig`)."""
        cfg = self.config
        prev = self._challenger
        count = 1
        if prev is not None:
            z0, r0, n0 = prev
            obs = np.isfinite(z) & np.isfinite(z0)
            d = (z - z0)[obs]
            s = (r + r0)[obs][:, obs]
            try:
                agree = bool(obs[0] and abs(d[0]) <= cfg.challenge_fraction * self.row_spacing_mm
                             and float(d @ np.linalg.solve(s, d)) <= cfg.gate_sigma**2)
            except np.linalg.LinAlgError:  # a degenerate noise: no evidence either way
                agree = False
            count = n0 + 1 if agree else 1
        self._challenger = (z.copy(), r.copy(), count)
        return count >= cfg.challenge_count

    def step(self, t_s: float, measurement: OffsetMeasurement | None, *, speed_mps: float | None = None,
             reason_if_none: str = "no measurement") -> FilterOutput:
        """Advance to time ``t_s`` and fold in one frame's measurement (or its absence)."""
        cfg = self.config
        if not math.isfinite(t_s) or (self.t_last is not None and t_s < self.t_last):
            self.time_errors += 1
            t_s = self.t_last if self.t_last is not None else 0.0
        if speed_mps is not None and not (math.isfinite(speed_mps) and abs(speed_mps) <= _MAX_SPEED_MPS):
            speed_mps = None
        lost_in_gap = (self.x is not None and self.t_last_update is not None
                       and t_s - self.t_last_update > cfg.max_coast_s)
        if lost_in_gap:  # a gap longer than the coast: the old state is stale; a measurement now starts afresh
            self.reset()
            self.t_last = t_s
        self.predict(t_s, speed_mps)
        reason = reason_if_none if measurement is None else "ok"
        accepted = False
        if measurement is not None and not (math.isfinite(measurement.offset_mm)
                                            and math.isfinite(measurement.confidence)):
            measurement, reason = None, "measurement not finite"
        if measurement is not None and abs(measurement.offset_mm) > _MAX_OFFSET_MM:
            measurement, reason = None, "measurement out of range"
        if measurement is not None:
            measurement = _sane(measurement)
        if measurement is not None and measurement.confidence < cfg.min_confidence:
            measurement, reason = None, "low confidence"
        if measurement is not None:
            z = np.array([measurement.offset_mm, measurement.heading_deg])
            noise = self._noise(measurement)
            if self.x is None:
                if measurement.confidence >= cfg.acquire_confidence:
                    self._acquire(t_s, z, noise)
                    accepted = True
                else:
                    reason = "too weak to acquire"
            else:
                # a measurement without a heading (image-space mode, no focal length) updates the offset only
                obs = np.isfinite(z)
                h = self._h[obs]
                innov = z[obs] - h @ self.x
                # the gate is the union of the models' validation regions: a manoeuvre that only the
                # manoeuvre model expects is still a measurement, not an outlier
                nu, s, _ = self._innovations(z, obs, noise)
                d2 = float(np.min(np.einsum("jm,jm->j", nu, np.linalg.solve(s, nu[..., None])[..., 0])))
                if abs(innov[0]) >= cfg.jump_fraction * self.row_spacing_mm:
                    reason = "jump to a neighbouring row rejected"
                elif d2 > cfg.gate_sigma**2:
                    reason = f"outlier rejected ({math.sqrt(d2):.1f} sigma)"
                if reason != "ok":
                    if measurement.confidence >= cfg.challenge_confidence and self._challenge(z, noise.r):
                        # dropped, not restarted on this measurement: the fit was told to look near the track,
                        # so its row may be the track's neighbour; the next fit, told nothing, picks afresh
                        self.reset()
                        self.t_last = t_s
                        reason = (f"row lost: {cfg.challenge_count} measurements in a row agreed with each other, "
                                  f"not with the track ({reason})")
                else:
                    if cfg.adaptive:
                        self._adapt_noise(np.where(obs, np.nan_to_num(z) - self.x[:2], 0.0), obs, noise)
                        noise = self._noise(measurement)
                    self._update(z, obs, noise)
                    self.t_last_update = t_s
                    self._challenger = None
                    accepted = True
            if accepted:
                self._frame_var = measurement.offset_std_mm * measurement.offset_std_mm  # (no OverflowError)
                self.curvature.predict(t_s, speed_mps)
                self.curvature.update(measurement.curvature_data_1pm, measurement.curvature_data_std_1pm)
        if accepted and math.isfinite(measurement.heading_deg):
            self.heading_known = True
        implausible = (not accepted and self.x is not None and self.heading_known
                       and math.isfinite(float(self.x[1])) and abs(float(self.x[1])) > cfg.max_heading_deg)
        if implausible:
            heading_now = float(self.x[1])
            self.reset()
            self.t_last = t_s
            reason = f"row lost: heading {heading_now:+.0f}° beyond ±{cfg.max_heading_deg:g}° ({reason})"
        if lost_in_gap and self.x is None:  # (a measurement that re-acquired the row is the frame's news instead)
            reason = f"row lost: no accepted measurement for more than {cfg.max_coast_s:g} s ({reason})"
        if self.x is None:
            return FilterOutput(LOST, math.nan, math.nan, math.nan, 0.0, False, reason)
        std = self.stated_std_mm()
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
