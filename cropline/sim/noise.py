"""A perception error model fitted to recorded runs: what the camera's offset gets wrong, and how it is correlated.

The simulator's perception reports, for each frame, the offset the implement would have ``D`` ahead (the view
centre) and the heading (see :mod:`cropline.sim.field`). This module models the error of that view-centre offset
as the sum of

- a **bias** ``b`` (mm): a mount or calibration offset that does not change over a run, and its run-to-run
  spread ``σ_b`` (a different bias each run: a re-mounted camera, a different field's plants);
- a **scale error** ``s``: measured = (1 + s)·true — the pixel-to-mm factor of the first paper's Eq. 10 being off
  (a wrong camera height or pitch, a wrong row spacing in image-space mode);
- a **Gauss–Markov process in distance** (σ_gm mm, correlation length L m): errors that persist over metres of
  travel (a gap in the row, a weed patch, a plant leaning across the row, the tracker's own lag) — exactly what
  a Kalman filter that assumes white measurement noise cannot average away;
- **cab roll and pitch** (σ in degrees, correlation time τ s, Gauss–Markov in time): roll shifts the camera's
  ground point sideways by ``h·tan(roll)``; pitch changes the pixel-to-mm scale by ``−cot(θ)·δθ`` (θ the mount
  pitch), so its error is proportional to the true offset;
- **white** noise (σ_w mm at standstill, growing by ``white_per_mps`` mm per m/s of speed);
- occasional **outliers** (probability, σ) and **lost** frames (probability).

:func:`fit_noise_model` estimates every parameter from pairs of ``cropline offset`` runs (``offsets.csv``) and
their ground truth (``cropline synth video``'s ``ground_truth.csv``), read by the project's validated readers
(:func:`cropline.sim.field.measured_offsets_from_csv`, :func:`cropline.eval.offset_eval.read_ground_truth_csv`).
Roll and pitch are only identifiable when the ground truth carries the cab's attitude (``roll_deg`` /
``pitch_deg`` columns); otherwise they are reported as not identified and kept at 0 (a rigid synthetic camera has
none). :func:`save_noise_model` / :func:`load_noise_model` write and read the YAML file that
``cropline simulate run --noise-model`` takes.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from cropline.errors import InputError

#: Correlation lags used to fit the Gauss–Markov part, frames.
MAX_FIT_LAG = 30
#: Residuals beyond this many robust sigmas count as outliers.
OUTLIER_SIGMAS = 5.0


@dataclass(frozen=True)
class NoiseModel:
    """The perception error of the view-centre offset (see the module docstring). Units: mm, m, s, degrees.

    Attributes:
        white_mm: white-noise σ at standstill; white_per_mps: added per m/s of speed.
        gm_sigma_mm, gm_length_m: Gauss–Markov in distance: stationary σ and correlation length (0: none).
        bias_mm: constant offset; bias_sigma_mm: run-to-run σ of the bias (drawn once per run).
        scale_error: relative scale error (0.02 = reads 2 % too large).
        roll_sigma_deg, pitch_sigma_deg, attitude_time_s: cab roll / pitch, Gauss–Markov in time.
        camera_height_mm, camera_pitch_deg: the mount, for the roll and pitch effects (the paper's 2.5 m, 30°).
        heading_noise_deg: white σ of the reported heading.
        outlier_probability, outlier_mm: gross errors.
        lost_probability: frames without a row.
        source: where the numbers come from (fitted from which runs, or "chosen").
        fit: per-parameter notes of the fit (e.g. "not identified").
    """

    white_mm: float = 5.0
    white_per_mps: float = 0.0
    gm_sigma_mm: float = 0.0
    gm_length_m: float = 2.0
    bias_mm: float = 0.0
    bias_sigma_mm: float = 0.0
    scale_error: float = 0.0
    roll_sigma_deg: float = 0.0
    pitch_sigma_deg: float = 0.0
    attitude_time_s: float = 1.0
    camera_height_mm: float = 2500.0
    camera_pitch_deg: float = 30.0
    heading_noise_deg: float = 0.1
    outlier_probability: float = 0.0
    outlier_mm: float = 80.0
    lost_probability: float = 0.0
    source: str = "chosen"
    fit: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise InputError(f"noise model {f.name} = {v!r} is not a finite number", field=f.name)
        for name in ("white_mm", "gm_sigma_mm", "bias_sigma_mm", "roll_sigma_deg", "pitch_sigma_deg", "heading_noise_deg",
                     "outlier_mm"):
            if getattr(self, name) < 0:
                raise InputError(f"noise model {name} must be >= 0, got {getattr(self, name)}", field=name)
        for name in ("outlier_probability", "lost_probability"):
            if not 0 <= getattr(self, name) <= 1:
                raise InputError(f"noise model {name} must be in [0, 1], got {getattr(self, name)}", field=name)
        if self.gm_length_m <= 0 or self.attitude_time_s <= 0:
            raise InputError("noise model gm_length_m and attitude_time_s must be > 0", field="gm_length_m")

    def total_sigma_mm(self, speed_mps: float = 0.0) -> float:
        """σ of the stationary error parts (white + Gauss–Markov + roll), mm, at ``speed_mps``."""
        roll = self.camera_height_mm * math.tan(math.radians(self.roll_sigma_deg))
        return math.sqrt((self.white_mm + self.white_per_mps * speed_mps) ** 2 + self.gm_sigma_mm**2 + roll**2)


class NoiseSampler:
    """Draws one run's error sequence frame by frame: ``error_mm(x_m, t_s, speed_mps, true_mm)``."""

    def __init__(self, model: NoiseModel, rng: np.random.Generator) -> None:
        self.model = model
        self.rng = rng
        self._gm = rng.normal(0.0, model.gm_sigma_mm) if model.gm_sigma_mm > 0 else 0.0
        self._roll = rng.normal(0.0, model.roll_sigma_deg) if model.roll_sigma_deg > 0 else 0.0
        self._pitch = rng.normal(0.0, model.pitch_sigma_deg) if model.pitch_sigma_deg > 0 else 0.0
        self._x = None
        self._t = None
        self._bias = model.bias_mm + (rng.normal(0.0, model.bias_sigma_mm) if model.bias_sigma_mm > 0 else 0.0)

    def error_mm(self, x_m: float, t_s: float, speed_mps: float, true_mm: float) -> float:
        m, rng = self.model, self.rng
        if self._x is not None:
            if m.gm_sigma_mm > 0:
                phi = math.exp(-abs(x_m - self._x) / m.gm_length_m)
                self._gm = phi * self._gm + math.sqrt(1 - phi * phi) * rng.normal(0.0, m.gm_sigma_mm)
            a = math.exp(-abs(t_s - self._t) / m.attitude_time_s)
            if m.roll_sigma_deg > 0:
                self._roll = a * self._roll + math.sqrt(1 - a * a) * rng.normal(0.0, m.roll_sigma_deg)
            if m.pitch_sigma_deg > 0:
                self._pitch = a * self._pitch + math.sqrt(1 - a * a) * rng.normal(0.0, m.pitch_sigma_deg)
        self._x, self._t = x_m, t_s
        cot = 1.0 / math.tan(math.radians(m.camera_pitch_deg))
        scale = m.scale_error - cot * math.radians(self._pitch)
        err = self._bias + scale * true_mm + self._gm + m.camera_height_mm * math.tan(math.radians(self._roll))
        err += rng.normal(0.0, m.white_mm + m.white_per_mps * speed_mps)
        if m.outlier_probability > 0 and rng.random() < m.outlier_probability:
            err += rng.normal(0.0, m.outlier_mm)
        return err

    def lost(self) -> bool:
        return self.model.lost_probability > 0 and self.rng.random() < self.model.lost_probability

    def heading_error_deg(self) -> float:
        return self.rng.normal(0.0, self.model.heading_noise_deg) if self.model.heading_noise_deg > 0 else 0.0


# ---------------------------------------------------------------------------------------------------- fitting


@dataclass(frozen=True)
class ErrorSeries:
    """One recorded run's view-centre error against the truth, valid frames only, shape ``(N,)`` each."""

    distance_m: np.ndarray
    time_s: np.ndarray
    true_mm: np.ndarray
    error_mm: np.ndarray
    heading_error_deg: np.ndarray
    roll_deg: np.ndarray | None
    pitch_deg: np.ndarray | None
    speed_mps: float
    lost_fraction: float
    frames: int


#: From the recorded run's implement point to the camera's view centre, mm: ``cropline offset`` and ``cropline synth
#: video`` put the implement at the tractor origin by default (the camera file's ``implement_*``), and the paper
#: camera's view centre is 4.33 m ahead of it (``cropline geometry footprint``). The simulator's D = 6.33 m adds
#: the 2 m from there back to the weeder's tools, so the error at 4.33 m here IS the error of the simulator's
#: view-centre offset. (Fitting at 6.33 m instead would extrapolate the fitted line 2 m past the view centre and
#: double the error: 11–13 mm instead of 4–7 mm on the project's drives.)
VIEW_DISTANCE_MM = 4330.0


def error_series(offsets_csv: str | Path, ground_truth_csv: str | Path, *, lookahead_mm: float = VIEW_DISTANCE_MM,
                 column: str = "offset_mm") -> ErrorSeries:
    """Join a ``cropline offset`` run with its ground truth by frame and return the view-centre error.

    Both offsets are moved ``lookahead_mm`` ahead along their heading (``offset + D·tan(heading)``): the quantity
    the simulator's perception reports (see :data:`VIEW_DISTANCE_MM`). ``column`` picks ``offset_mm`` (filtered: what the hand-off sends) or
    ``raw_offset_mm`` (the per-frame fit).
    """
    import csv

    from cropline.eval.offset_eval import read_ground_truth_csv
    from cropline.sim.field import measured_offsets_from_csv

    measured = measured_offsets_from_csv(offsets_csv)
    with Path(offsets_csv).open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.DictReader(fh)
        names = [c.strip() for c in reader.fieldnames or []]
        if "frame" not in names:
            raise InputError("needs a frame column to join with the ground truth", path=offsets_csv, line=1)
        if column not in names:
            raise InputError(f"has no {column} column", path=offsets_csv, line=1, field="--column")
        frames, values = [], []
        for row in reader:
            row = {k.strip(): (v or "").strip() for k, v in row.items() if k is not None}
            frames.append(int(float(row["frame"])))
            text = row.get(column, "")
            values.append(float(text) if text and text.lower() != "nan" else math.nan)
    with Path(ground_truth_csv).open(newline="", encoding="utf-8-sig") as fh:
        gt_names = [c.strip() for c in (csv.DictReader(fh).fieldnames or [])]
    attitude = tuple(c for c in ("roll_deg", "pitch_deg") if c in gt_names)
    gt = read_ground_truth_csv(ground_truth_csv, columns=("frame", "time_s", "distance_mm", "heading_deg",
                                                         "offset_mm", *attitude))
    index = {int(f): i for i, f in enumerate(gt["frame"])}
    value = np.asarray(values, dtype=np.float64)
    if column == "offset_mm":
        value = measured.offset_mm
    lost = ~np.isfinite(value)
    keep = [k for k, f in enumerate(frames) if f in index and not lost[k]]
    if len(keep) < 10:
        raise InputError(f"only {len(keep)} frames with an offset match the ground truth by frame (need 10)",
                         path=offsets_csv)
    g = np.array([index[frames[k]] for k in keep])
    kk = np.asarray(keep)
    head_m = measured.heading_deg[kk]
    head_m = np.where(np.isfinite(head_m), head_m, gt["heading_deg"][g])
    true_view = gt["offset_mm"][g] + lookahead_mm * np.tan(np.radians(gt["heading_deg"][g]))
    meas_view = value[kk] + lookahead_mm * np.tan(np.radians(head_m))
    dist = gt["distance_mm"][g] / 1000.0
    t = gt["time_s"][g]
    speed = float((dist[-1] - dist[0]) / max(t[-1] - t[0], 1e-9))
    matched = [k for k, f in enumerate(frames) if f in index]
    return ErrorSeries(distance_m=dist, time_s=t, true_mm=true_view, error_mm=meas_view - true_view,
                       heading_error_deg=head_m - gt["heading_deg"][g],
                       roll_deg=gt["roll_deg"][g] if "roll_deg" in attitude else None,
                       pitch_deg=gt["pitch_deg"][g] if "pitch_deg" in attitude else None, speed_mps=speed,
                       lost_fraction=float(np.mean(lost[matched])) if matched else 0.0, frames=len(matched))


def _robust_sigma(x: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if x.size else 0.0


def fit_gauss_markov(residual_mm: np.ndarray, step_m: float, *, max_lag: int = MAX_FIT_LAG
                     ) -> tuple[float, float, float]:
    """(white σ, Gauss–Markov σ, correlation length m) of a residual series sampled every ``step_m`` of travel.

    Autocovariance γ(0) = σ_w² + σ_gm², γ(k) = σ_gm²·exp(−k·step/L) for k ≥ 1: a least-squares line through
    ln γ(k) over the lags where γ is clearly positive gives σ_gm² (intercept) and L (slope); σ_w² is what is
    left of γ(0). No correlated part found (fewer than two positive lags, or a non-decaying fit): (σ, 0, NaN).
    """
    r = np.asarray(residual_mm, dtype=np.float64)
    r = r - r.mean()
    n = r.size
    var = float(np.mean(r * r))
    lags = np.arange(1, min(max_lag, n // 4) + 1)
    gam = np.array([float(np.mean(r[:-k] * r[k:])) for k in lags])
    ok = gam > 0.05 * var
    # use the leading run of positive lags only
    run = int(np.argmin(ok)) if not ok.all() else ok.size
    if run < 2 or step_m <= 0:
        return math.sqrt(var), 0.0, math.nan
    k, y = lags[:run].astype(np.float64), np.log(gam[:run])
    slope, intercept = np.polyfit(k, y, 1)
    if slope >= 0:
        return math.sqrt(var), 0.0, math.nan
    gm_var = min(math.exp(intercept), var)
    return math.sqrt(max(var - gm_var, 0.0)), math.sqrt(gm_var), float(-step_m / slope)


def fit_noise_model(series: list[ErrorSeries], *, camera_height_mm: float = 2500.0,
                    camera_pitch_deg: float = 30.0, source: str = "") -> NoiseModel:
    """Fit every parameter of :class:`NoiseModel` to one or more runs' error series (see the module docstring).

    Bias and scale: a robust linear fit of the error on the true offset, all runs pooled (outliers beyond
    :data:`OUTLIER_SIGMAS` robust σ removed, then refitted). Roll / pitch: regression of the residual on
    ``h·tan(roll)`` and ``−cot θ·pitch·true`` when the truth has them. Gauss–Markov + white: from each run's
    residual autocovariance (:func:`fit_gauss_markov`), pooled by frame count; with runs at two or more speeds
    the white σ is fitted as ``white_mm + white_per_mps·V``.
    """
    if not series:
        raise InputError("fit-noise needs at least one run", field="RUN.csv")
    notes: dict[str, str] = {}
    true = np.concatenate([s.true_mm for s in series])
    err = np.concatenate([s.error_mm for s in series])
    keep = np.ones(err.size, dtype=bool)
    bias, scale = float(np.median(err)), 0.0
    spread_ok = float(np.ptp(true)) > 20.0 if true.size else False
    for _ in range(3):
        if spread_ok:
            scale, bias = (float(v) for v in np.polyfit(true[keep], err[keep], 1))
        else:
            bias = float(np.mean(err[keep]))
        res = err - bias - scale * true
        sig = _robust_sigma(res[keep])
        keep = np.abs(res - np.median(res[keep])) <= OUTLIER_SIGMAS * max(sig, 1e-6)
    if not spread_ok:
        notes["scale_error"] = "not identified: the true offset varied by < 20 mm; kept at 0"
    res = err - bias - scale * true
    outliers = ~keep
    notes["bias_mm"] = notes.get("bias_mm", "fitted: robust linear fit of error on true offset")
    notes.setdefault("scale_error", "fitted: slope of that fit (Eq. 10's pixel-to-mm error)")
    # attitude
    roll_sigma = pitch_sigma = 0.0
    attitude_time = 1.0
    has_roll = all(s.roll_deg is not None for s in series)
    has_pitch = all(s.pitch_deg is not None for s in series)
    cot = 1.0 / math.tan(math.radians(camera_pitch_deg))
    cols, names = [], []
    if has_roll:
        cols.append(camera_height_mm * np.tan(np.radians(np.concatenate([s.roll_deg for s in series]))))
        names.append("roll")
    if has_pitch:
        cols.append(-cot * np.radians(np.concatenate([s.pitch_deg for s in series])) * true)
        names.append("pitch")
    if cols:
        a = np.stack(cols, axis=1)[keep]
        coef, *_ = np.linalg.lstsq(a, res[keep], rcond=None)
        res = res - np.stack(cols, axis=1) @ coef
        for nm, c in zip(names, coef, strict=True):
            notes[f"{nm}_gain"] = f"fitted regression gain {c:.3f} (1 = the geometric model)"
        if has_roll:
            roll_all = np.concatenate([s.roll_deg for s in series])
            roll_sigma = float(np.std(roll_all))
            attitude_time = _time_constant(series, "roll_deg")
        if has_pitch:
            pitch_sigma = float(np.std(np.concatenate([s.pitch_deg for s in series])))
    for nm, have in (("roll_sigma_deg", has_roll), ("pitch_sigma_deg", has_pitch)):
        notes[nm] = ("fitted: σ of the truth's attitude column" if have else
                     "not identified: the ground truth has no attitude column (a rigid camera); kept at 0")
    # correlated + white, per run
    whites, gms, lengths, weights, speeds = [], [], [], [], []
    start = 0
    for s in series:
        n = s.error_mm.size
        r = res[start:start + n][keep[start:start + n]]
        d = s.distance_m[keep[start:start + n]]
        start += n
        step = float(np.median(np.diff(d))) if d.size > 1 else 0.0
        w, g, length = fit_gauss_markov(r, step)
        whites.append(w)
        gms.append(g)
        lengths.append(length)
        weights.append(r.size)
        speeds.append(s.speed_mps)
    wts = np.asarray(weights, dtype=np.float64)
    # run-to-run bias: the spread of the runs' mean residuals beyond what the Gauss–Markov part explains (the
    # mean of a Gauss–Markov over a run of length ℓ has variance ≈ 2σ²L/ℓ)
    bias_sigma = 0.0
    if len(series) >= 2:
        means, expected = [], []
        start = 0
        for s, g, length in zip(series, gms, lengths, strict=True):
            n = s.error_mm.size
            k = keep[start:start + n]
            means.append(float(np.mean(res[start:start + n][k])))
            run_len = float(np.ptp(s.distance_m[k])) if k.any() else 0.0
            ell = length if math.isfinite(length) else 0.0
            expected.append(min(2 * g * g * ell / run_len, g * g) if run_len > 0 else g * g)
            start += n
        excess = float(np.var(means, ddof=1)) - float(np.mean(expected))
        bias_sigma = math.sqrt(excess) if excess > 0 else 0.0
        notes["bias_sigma_mm"] = (f"fitted from {len(series)} runs' mean residuals (weakly identified with few runs)"
                                  if excess > 0 else "the runs' means agree within the Gauss–Markov spread; 0")
    else:
        notes["bias_sigma_mm"] = "not identified: one run only; kept at 0"
    gm_sigma = float(np.sqrt(np.average(np.square(gms), weights=wts)))
    finite = [(length, w) for length, w in zip(lengths, wts, strict=True) if math.isfinite(length)]
    gm_length = float(np.average([f[0] for f in finite], weights=[f[1] for f in finite])) if finite else 2.0
    notes["gm_sigma_mm"] = "fitted: intercept of ln autocovariance over lags (per run, pooled)"
    notes["gm_length_m"] = ("fitted: decay of that autocovariance with distance" if finite else
                            "not identified: no correlated error found; 2.0 m chosen")
    white_per_mps = 0.0
    if len(set(np.round(speeds, 2))) >= 2:
        white_per_mps, white = (float(v) for v in np.polyfit(speeds, whites, 1, w=np.sqrt(wts)))
        if white < 0 or white_per_mps < 0:
            white, white_per_mps = float(np.average(whites, weights=wts)), 0.0
            notes["white_per_mps"] = "fitted slope was negative; kept at 0 (white σ pooled)"
        else:
            notes["white_per_mps"] = "fitted: white σ against run speed, weighted least squares"
    else:
        white = float(np.average(whites, weights=wts))
        notes["white_per_mps"] = "not identified: runs at one speed only; kept at 0"
    notes["white_mm"] = "fitted: autocovariance at lag 0 minus the Gauss–Markov part"
    head = np.concatenate([s.heading_error_deg for s in series])
    head_sigma = _robust_sigma(head[np.isfinite(head)]) if np.isfinite(head).any() else 0.1
    lost_p = float(np.average([s.lost_fraction for s in series], weights=[s.frames for s in series]))
    out_p = float(np.mean(outliers))
    out_mm = float(np.sqrt(np.mean(np.square(res[outliers])))) if outliers.any() else 80.0
    notes["outlier_mm"] = "fitted: rms of the residuals beyond 5 robust σ" if outliers.any() else \
        "no outlier seen; 80 mm chosen"
    return NoiseModel(white_mm=white, white_per_mps=white_per_mps, gm_sigma_mm=gm_sigma, gm_length_m=gm_length,
                      bias_mm=bias, bias_sigma_mm=bias_sigma, scale_error=scale, roll_sigma_deg=roll_sigma, pitch_sigma_deg=pitch_sigma,
                      attitude_time_s=attitude_time, camera_height_mm=camera_height_mm,
                      camera_pitch_deg=camera_pitch_deg, heading_noise_deg=head_sigma,
                      outlier_probability=out_p, outlier_mm=out_mm, lost_probability=lost_p,
                      source=source or f"fitted from {len(series)} run(s)", fit=notes)


def _time_constant(series: list[ErrorSeries], column: str) -> float:
    """Correlation time of an attitude column: lag-1 autocorrelation of each run → τ = −dt/ln ρ, averaged."""
    taus = []
    for s in series:
        x = getattr(s, column.replace("_deg", "_deg"))
        x = x - x.mean()
        if x.size < 3 or not np.any(x):
            continue
        rho = float(np.mean(x[:-1] * x[1:]) / np.mean(x * x))
        dt = float(np.median(np.diff(s.time_s)))
        if 0 < rho < 1:
            taus.append(-dt / math.log(rho))
    return float(np.mean(taus)) if taus else 1.0


def save_noise_model(model: NoiseModel, path: str | Path) -> Path:
    """Write ``model`` as YAML (every parameter, its source and the per-parameter fit notes)."""
    import yaml

    from cropline.fileio import atomic_open

    path = Path(path)
    data = {k: (float(v) if isinstance(v, float) else v) for k, v in asdict(model).items()}
    with atomic_open(path, "w") as fh:
        fh.write("# cropline perception error model (cropline.sim.noise.NoiseModel); units mm, m, s, degrees\n")
        yaml.safe_dump(data, fh, sort_keys=False, allow_unicode=True)
    return path


def load_noise_model(path: str | Path) -> NoiseModel:
    """Read a file written by :func:`save_noise_model`; unknown keys and bad values are refused by name."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise InputError("no such noise model file", path=path, field="--noise-model")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise InputError(f"not a YAML noise model ({type(exc).__name__})", path=path, field="--noise-model") from None
    if not isinstance(data, dict):
        raise InputError("a noise model is a YAML mapping", path=path, field="--noise-model")
    known = {f.name: f for f in fields(NoiseModel)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise InputError(f"unknown key(s) {', '.join(unknown)}", path=path, field="--noise-model",
                         hint=f"known: {', '.join(known)}")
    kwargs = {}
    for k, v in data.items():
        if k in ("source",):
            kwargs[k] = str(v)
        elif k == "fit":
            kwargs[k] = {str(a): str(b) for a, b in (v or {}).items()}
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(f"{k} = {v!r} is not a number", path=path, field=k)
            kwargs[k] = float(v)
    return NoiseModel(**kwargs)


#: The default perception error: fitted (:func:`fit_noise_model`, view distance 4.33 m, the filtered
#: ``offset_mm``) from the project's OWN synthetic drives — not a field measurement. Reproduce with::
#:
#:     for k, v in ((0, 1.56), (1, 2.25), (2, 5.0)):
#:         cropline synth video --out d$k --speed-kmh $v --fps 10 --distance-m 12 \
#:             --trajectory sine+random_walk --amplitude-mm 50 --period-m 9 --walk-mm 10 --seed $k
#:         cropline offset d$k/drive.mp4 --calib d$k/camera.yaml --gt d$k/ground_truth.csv --out r$k
#:     cropline simulate fit-noise r0/offsets.csv d0/ground_truth.csv r1/offsets.csv d1/ground_truth.csv \
#:         r2/offsets.csv d2/ground_truth.csv --out noise.yaml
#:
#: (classical detector, joint row fit, the paper's D435 mount; 278 + 193 + 87 frames.) Roll and pitch are not
#: identified by these drives (a rigid synthetic camera) and stay 0; a field recording with the cab's attitude
#: in the ground truth would set them.
SYNTHETIC_FIT = NoiseModel(
    white_mm=1.63, white_per_mps=0.24, gm_sigma_mm=5.42, gm_length_m=1.35, bias_mm=-2.45, bias_sigma_mm=5.08,
    scale_error=0.0016, roll_sigma_deg=0.0, pitch_sigma_deg=0.0, attitude_time_s=1.0, camera_height_mm=2500.0,
    camera_pitch_deg=30.0, heading_noise_deg=0.167, outlier_probability=0.0018, outlier_mm=43.3,
    lost_probability=0.0,
    source="fitted from cropline's own synthetic drives (3 drives, 1.56/2.25/5 km/h, 12 m each; "
           "cropline synth video + cropline offset), not a field measurement",
    fit={"roll_sigma_deg": "not identified (rigid synthetic camera); 0",
         "pitch_sigma_deg": "not identified (rigid synthetic camera); 0",
         "bias_sigma_mm": "from 3 runs' mean residuals: weakly identified"})
