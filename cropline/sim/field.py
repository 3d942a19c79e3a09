"""The world of a simulated field run: the tractor's lateral path, the row, the speed, and what the camera reports.

Frames and signs. ``x`` is the distance along the row (m), ``y`` lateral, positive to the RIGHT of the direction of
travel (mm). The row is at ``y_row(x)`` (straight, 0, in the paper's foam-board test), the tractor's centre line at
the implement's position is ``y_tractor(x)``, and the implement sits at ``y_tractor + shift`` where ``shift`` is
the side-shifter's displacement from centre (cylinder extension − stroke/2; extending moves the implement right).
The implement's offset from the row, the quantity everything is scored on, is
``offset = y_tractor + shift − y_row`` — positive: right of the row, as the project's sign convention says.

The camera rides on the tractor and looks ``D = lookahead_mm`` ahead of the implement along the tractor's
heading ψ. What it measures for a frame taken with the implement at ``x`` is the offset the implement *would*
have at ``x + D`` with zero shift if the tractor kept its heading::

    measured(x) = y_tractor(x) + D·tan ψ(x) − y_row(x + D)  + noise

That is exactly why delay compensation matters: acting on it at once corrects the implement for ground it is not
on; acting after the tractor has driven ``D`` is right up to how much the tractor turned meanwhile.

Perception is modelled by its measured properties (:class:`PerceptionConfig`): frame rate, latency and its
jitter, Gaussian noise that grows with speed (vibration), occasional outliers (a neighbouring row or a weed
picked up), and frames where the row is lost. It is a statistical model, not a renderer: for the real
pipeline's output feed a ``cropline offset`` CSV instead (:func:`measured_offsets_from_csv`).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cropline.errors import InputError

#: Grid step of the generated paths, m.
PATH_STEP_M = 0.01
#: Forward speed correlation time for the slow speed variation, s.
SPEED_CORRELATION_S = 2.0


def kmh_to_mps(speed_kmh: float) -> float:
    return speed_kmh / 3.6


@dataclass(frozen=True)
class FieldConfig:
    """One run's field and tractor.

    Attributes:
        speed_kmh: mean forward speed (the paper: 0.63, 1.56, 2.25 km/h).
        run_length_m: distance driven (the paper: 20 m).
        initial_offset_mm: implement offset from the row at the start, the paper's ``d`` in Eq. 13 (the paper
            does not give it; assumed 50 mm, a third of the 150 mm stroke).
        plant_spacing_mm: the simulated maize spacing (300 mm); tracking error is sampled at the plants.
        lookahead_mm: ``D``, camera-view centre to implement along the travel direction. 6330 mm = the view
            centre 4.33 m ahead of the 2.5 m high, 30°-pitched camera (``cropline geometry footprint``) plus an
            assumed 2.0 m from the camera back to the weeder's tools.
        drift_amplitude_mm, drift_wavelength_m: sinusoidal lateral drift of the tractor (0: none).
        wander_mm, wander_length_m: the driver's steering wander, a smooth random lateral deviation with standard
            deviation ``wander_mm`` and correlation length ``wander_length_m`` (white noise smoothed twice by an
            exponential filter of that length, so the heading stays continuous; 0: none). It is mean-reverting,
            as a driver steers back toward the line, unlike a pure heading random walk.
        speed_variation: relative standard deviation of the slowly varying forward speed (clods, throttle).
        row_wave_amplitude_mm, row_wave_length_m: a sinusoidal wave of the row itself (a planter that wandered;
            0: none). The tractor does not follow it (a driver steers on the field's line, not on 15 mm waves).
        row_radius_m: the row curves right with this radius (0: straight); the tractor follows the curve (its
            rear axle on the curve, plus the initial offset, drift and wander).
        implement_lever_mm: a rigid 3-point implement this far behind the rear axle (0: the implement follows the
            tractor's path, the old trailed-point model). With a lever the implement swings opposite to the
            tractor's yaw (``y_imp = y_axle − L·tan ψ``) and off-tracks inside a curve by ``L²/2R``.
        camera_mount: ``"cab"`` (D ≈ 6.3 m, the paper) or ``"implement"`` (the camera on the implement's fixed
            frame, not on the shifting platform; ``lookahead_mm`` is then D ≈ 1–2 m). Both are rigid with the
            tractor, so the same formula holds; the label is for the tables.
        sway_mm, sway_length_m: lower-link sway of a 3-point implement — the implement moves sideways against the
            tractor within the check chains' play, driven by the soil (a Gauss–Markov in distance, σ ``sway_mm``
            over ``sway_length_m``; 0: none). A cab camera does not see it; a camera on the implement frame does.
        score_seen_ground_only: score tracking (RMSE, p95, % within the band) only where the implement is over
            ground the camera has seen (``x ≥ D``): the paper's runs start cold, so the first ``D`` of a run is
            blind for every loop; a field run would start with the camera already running (False: the paper).
    """

    speed_kmh: float
    run_length_m: float = 20.0
    initial_offset_mm: float = 50.0
    plant_spacing_mm: float = 300.0
    lookahead_mm: float = 6330.0
    drift_amplitude_mm: float = 0.0
    drift_wavelength_m: float = 12.0
    wander_mm: float = 0.0
    wander_length_m: float = 4.0
    speed_variation: float = 0.03
    row_wave_amplitude_mm: float = 0.0
    row_wave_length_m: float = 10.0
    row_radius_m: float = 0.0
    implement_lever_mm: float = 0.0
    camera_mount: str = "cab"
    sway_mm: float = 0.0
    sway_length_m: float = 3.0
    score_seen_ground_only: bool = False

    @property
    def speed_mps(self) -> float:
        return kmh_to_mps(self.speed_kmh)

    def __post_init__(self) -> None:
        if not self.speed_kmh > 0:
            raise InputError(f"speed must be > 0 km/h, got {self.speed_kmh}", field="--speeds")
        if not self.run_length_m > 0:
            raise InputError(f"run length must be > 0 m, got {self.run_length_m}", field="--run-length-m")
        if self.row_radius_m and abs(self.row_radius_m) < 20.0:
            raise InputError(f"row radius {self.row_radius_m} m is tighter than 20 m", field="--row-radius-m")
        if not 0 <= self.implement_lever_mm < 20_000:
            raise InputError("implement lever must be in [0, 20000) mm", field="--implement-lever-mm")
        if self.camera_mount not in ("cab", "implement"):
            raise InputError(f"camera mount {self.camera_mount!r} is not cab or implement", field="--camera")


#: Named field scenarios: overrides of :class:`FieldConfig`'s defaults.
#: ``paper`` is the paper's protocol (tractor parallel to a straight row, an initial offset, nothing else);
#: ``drift`` starts 40 mm off (so that the drift stays inside the ±75 mm stroke) and adds a slow sinusoidal drift
#: (10 mm, 15 m wavelength: heading up to 0.24°) and steering wander (σ 10 mm over 4 m: heading ~0.2° rms).
#: ``wavy`` adds a 15 mm, 10 m wave to the row itself; ``curved500`` / ``curved200`` bend the row (R 500 / 200 m)
#: with the tractor following the curve; ``rigid`` is ``drift`` with a rigid implement 2 m behind the rear axle.
_DRIFT = {"initial_offset_mm": 40.0, "drift_amplitude_mm": 10.0, "drift_wavelength_m": 15.0, "wander_mm": 10.0,
          "wander_length_m": 4.0}
SCENARIOS: dict[str, dict[str, float]] = {
    "paper": {},
    "drift": _DRIFT,
    "wavy": {**_DRIFT, "row_wave_amplitude_mm": 15.0, "row_wave_length_m": 10.0},
    "curved500": {**_DRIFT, "row_radius_m": 500.0},
    "curved200": {**_DRIFT, "row_radius_m": 200.0},
    "rigid": {**_DRIFT, "implement_lever_mm": 2000.0},
    "sway": {**_DRIFT, "implement_lever_mm": 2000.0, "sway_mm": 8.0, "sway_length_m": 3.0},
}
#: Camera mounts: the look-ahead D for each (cab: the paper's 30°-pitched camera, 4.33 m view centre + 2 m to the
#: tools, see ``lookahead_mm``; implement: a camera on the implement frame looking 1.5 m ahead of the tools, chosen).
CAMERA_LOOKAHEAD_MM: dict[str, float] = {"cab": 6330.0, "implement": 1500.0}


def scenario(name: str, speed_kmh: float, **overrides) -> FieldConfig:
    """A :class:`FieldConfig` for a named scenario (see :data:`SCENARIOS`)."""
    if name not in SCENARIOS:
        raise InputError(f"unknown scenario {name!r}", field="--scenario", hint=f"one of {', '.join(SCENARIOS)}")
    return FieldConfig(speed_kmh=speed_kmh, **{**SCENARIOS[name], **overrides})


@dataclass(frozen=True)
class PerceptionConfig:
    """The vision pipeline as the loop sees it.

    Attributes:
        frame_rate_hz: offsets per second (assumed 10: TIA-YOLOv5 on a Jetson NX; the paper gives 20.8 FPS on a
            desktop GPU).
        latency_s: capture → offset ready (recognition + computation), the paper's T_s without the link.
        latency_jitter_s: standard deviation of that latency.
        noise_mm: standard deviation of the offset at standstill (0.4 px at the 11.9 mm/px of the paper
            camera's centre row ≈ 5 mm for a line fitted through a handful of plants).
        vibration_mm_per_mps: extra noise per m/s of speed (the paper blames its falling accuracy on an unsteady
            mount at speed; assumed 2 mm per m/s).
        heading_noise_deg: standard deviation of the heading the line fit reports, at standstill (a line
            through ~20 plants over ~6 m with 15 mm scatter: about 0.1°); it grows with speed in the same
            proportion as the offset noise.
        outlier_probability: chance that a frame's offset is a gross error (wrong row, weed patch).
        outlier_mm: standard deviation of such a gross error.
        row_lost_probability: chance that a frame finds no row (sent with ROW_LOST, offset NaN).
        error_model: a :class:`cropline.sim.noise.NoiseModel` (white + Gauss–Markov in distance + bias + scale +
            cab roll/pitch, fitted to recorded runs); when given it replaces the noise, heading noise, outlier and
            lost-row settings above.
    """

    frame_rate_hz: float = 10.0
    latency_s: float = 0.15
    latency_jitter_s: float = 0.02
    noise_mm: float = 5.0
    vibration_mm_per_mps: float = 2.0
    heading_noise_deg: float = 0.1
    outlier_probability: float = 0.02
    outlier_mm: float = 80.0
    row_lost_probability: float = 0.02
    error_model: object | None = None

    def noise_at(self, speed_mps: float) -> float:
        return self.noise_mm + self.vibration_mm_per_mps * speed_mps

    def heading_noise_at(self, speed_mps: float) -> float:
        return self.heading_noise_deg * (self.noise_at(speed_mps) / self.noise_mm if self.noise_mm > 0 else 1.0)


@dataclass(frozen=True)
class FieldPath:
    """Tractor path and row on a regular grid in ``x``.

    Attributes:
        x_m: shape ``(N,)``, distance along the row, m, step :data:`PATH_STEP_M`, from 0 past ``run + D``.
        y_tractor_mm: shape ``(N,)``, tractor centre line at the implement, lateral mm (positive right).
        heading_rad: shape ``(N,)``, tractor heading relative to the row direction, rad (positive: turning right).
        y_row_mm: shape ``(N,)``, the row's lateral position, mm.
        lever_mm: rigid-implement lever behind the rear axle (0: trailed point; see :class:`FieldConfig`). With
            a lever, ``y_tractor_mm``/``heading_rad`` are the rear axle's, indexed by the IMPLEMENT's ``x``
            (the axle is at ``x + lever``), and the implement's zero-shift position is ``y_axle − L·tan ψ``.
    """

    x_m: np.ndarray
    y_tractor_mm: np.ndarray
    heading_rad: np.ndarray
    y_row_mm: np.ndarray
    lever_mm: float = 0.0
    sway_mm: np.ndarray | None = None
    camera_on_implement: bool = False

    @property
    def y_implement_mm(self) -> np.ndarray:
        """Shape ``(N,)``: the implement's zero-shift lateral position at each ``x`` (with its lower-link sway), mm."""
        y = self.y_tractor_mm if self.lever_mm == 0 else self.y_tractor_mm - self.lever_mm * np.tan(self.heading_rad)
        return y if self.sway_mm is None else y + self.sway_mm

    def at(self, x_m: float, values: np.ndarray) -> float:
        return float(np.interp(x_m, self.x_m, values))

    def offset_at_zero_shift_mm(self, x_m: float) -> float:
        """The implement's offset from the row at ``x`` if the shifter were centred."""
        return self.at(x_m, self.y_implement_mm) - self.at(x_m, self.y_row_mm)

    def camera_offset_mm(self, x_m: float, lookahead_mm: float) -> float:
        """Noise-free camera measurement with the implement at ``x`` (see the module docstring): the row's
        lateral position ``D`` ahead of the implement, relative to the implement's zero-shift line extended
        along the tractor's heading (a camera rigid with the tractor: cab or implement frame)."""
        seen = (self.at(x_m, self.y_tractor_mm) + (lookahead_mm - self.lever_mm) * math.tan(self.at(x_m, self.heading_rad))
                - self.at(x_m + lookahead_mm / 1000.0, self.y_row_mm))
        if self.camera_on_implement and self.sway_mm is not None:  # the camera sways with the implement frame
            seen += self.at(x_m, self.sway_mm)
        return seen

    def camera_heading_deg(self, x_m: float, lookahead_mm: float) -> float:
        """Noise-free tractor heading relative to the row at the view centre, degrees (positive: pointing right of
        it), the protocol's ``heading_deg``."""
        x_view = x_m + lookahead_mm / 1000.0
        row_slope = float(np.interp(x_view, self.x_m, np.gradient(self.y_row_mm, self.x_m * 1000.0)))
        return math.degrees(self.at(x_m, self.heading_rad) - math.atan(row_slope))


def make_path(field: FieldConfig, rng: np.random.Generator) -> FieldPath:
    """Generate the tractor's path: initial offset + sinusoidal drift + steering wander, on the row's curve; the
    row itself straight, curved (``row_radius_m``) and/or wavy (``row_wave_amplitude_mm``).

    The drift and the wander are zero at ``x = 0``, so the run starts at exactly ``initial_offset_mm`` (with a
    lever: the implement's start differs by its swing ``−L·tan ψ(0)`` and the off-tracking ``−L²/2R``; the run's
    ``d`` is always the implement's actual start, :meth:`FieldPath.offset_at_zero_shift_mm` at 0).
    """
    length = field.run_length_m + field.lookahead_mm / 1000.0 + 1.0
    x = np.arange(0.0, length + PATH_STEP_M, PATH_STEP_M)
    lever_m = field.implement_lever_mm / 1000.0
    x_axle = x + lever_m
    curve = (lambda s: 1000.0 * s * s / (2.0 * field.row_radius_m)) if field.row_radius_m else (lambda s: 0.0 * s)
    y_row = curve(x)
    if field.row_wave_amplitude_mm > 0:
        phase = rng.uniform(0, 2 * math.pi)
        y_row = y_row + field.row_wave_amplitude_mm * np.sin(2 * math.pi * x / field.row_wave_length_m + phase)
    y = np.full_like(x, field.initial_offset_mm)
    if field.drift_amplitude_mm > 0:
        phase = rng.uniform(0, 2 * math.pi)
        k = 2 * math.pi / field.drift_wavelength_m
        y += field.drift_amplitude_mm * (np.sin(k * x + phase) - math.sin(phase))
    if field.wander_mm > 0:
        y += field.wander_mm * _smooth_noise(len(x), field.wander_length_m / PATH_STEP_M, rng)
    y = y + curve(x_axle)
    heading = np.arctan(np.gradient(y, x * 1000.0))
    sway = None
    if field.sway_mm > 0:
        sway = field.sway_mm * _smooth_noise(len(x), field.sway_length_m / PATH_STEP_M, rng)
    return FieldPath(x_m=x, y_tractor_mm=y, heading_rad=heading, y_row_mm=y_row, lever_mm=field.implement_lever_mm,
                     sway_mm=sway, camera_on_implement=field.camera_mount == "implement")


def _smooth_noise(n: int, length_steps: float, rng: np.random.Generator) -> np.ndarray:
    """Zero-mean, unit-variance smooth noise of correlation length ``length_steps``, starting at 0, shape ``(n,)``."""
    a = math.exp(-1.0 / length_steps)
    warm = int(5 * length_steps)
    w = rng.normal(0.0, 1.0, n + warm)
    out = np.empty_like(w)
    for _ in range(2):
        acc = 0.0
        for i, value in enumerate(w):
            acc = a * acc + (1 - a) * value
            out[i] = acc
        w = out.copy()
    w = w[warm:]
    w -= w[0]
    return w / max(float(np.std(w)), 1e-12)


def speed_profile(field: FieldConfig, duration_s: float, dt_s: float, rng: np.random.Generator) -> np.ndarray:
    """Forward speed at each step, m/s: the mean times (1 + an Ornstein–Uhlenbeck variation), shape ``(n,)``."""
    n = int(math.ceil(duration_s / dt_s)) + 1
    if field.speed_variation <= 0:
        return np.full(n, field.speed_mps)
    a = math.exp(-dt_s / SPEED_CORRELATION_S)
    kick = field.speed_variation * math.sqrt(1 - a * a)
    z = np.empty(n)
    z[0] = 0.0
    noise = rng.normal(0.0, kick, n)
    for i in range(1, n):
        z[i] = a * z[i - 1] + noise[i]
    return field.speed_mps * np.clip(1.0 + z, 0.5, 1.5)


@dataclass(frozen=True)
class MeasuredOffsets:
    """A recorded offset stream (from ``cropline offset``) used in place of the perception model.

    The semantics are ``cropline offset``'s: ``offset_mm`` is the implement's offset *now* (the fitted row line
    extended back to the implement), ``heading_deg`` the tractor's heading relative to the row (positive: pointing
    right of it). What the camera saw at the view centre ``D`` ahead is then ``offset + D·tan(heading)``.

    Attributes:
        time_s: shape ``(N,)``, capture time relative to the first frame, s, increasing.
        offset_mm: shape ``(N,)``, measured offsets (NaN where the row was lost).
        heading_deg: shape ``(N,)``, heading if the CSV has a ``heading_deg`` column, else NaN.
        confidence: shape ``(N,)`` in [0, 1].
        latency_s: shape ``(N,)``, each frame's measured processing time (``t_total_ms`` column), NaN if absent.
    """

    time_s: np.ndarray
    offset_mm: np.ndarray
    heading_deg: np.ndarray
    confidence: np.ndarray
    latency_s: np.ndarray

    def offset_at_view_mm(self, lookahead_mm: float) -> np.ndarray:
        """What the camera saw ``lookahead_mm`` ahead of the implement: ``offset + D·tan(heading)`` (heading NaN: 0)."""
        heading = np.where(np.isfinite(self.heading_deg), self.heading_deg, 0.0)
        return self.offset_mm + lookahead_mm * np.tan(np.radians(heading))


_TIME_COLUMNS = ("timestamp_s", "time_s", "t_s", "t")
_LOST_COLUMNS = ("row_lost", "lost")
#: ``cropline offset``'s ``state`` column: these states carry no usable offset.
_LOST_STATES = ("lost",)


def measured_offsets_from_csv(path: str | Path, *, frame_rate_hz: float | None = None) -> MeasuredOffsets:
    """Read a CSV with an ``offset_mm`` column; time from ``timestamp_s``/``time_s``/``t_s``/``t`` or ``frame``
    (or row order) at ``frame_rate_hz``; optional ``heading_deg``, ``confidence``, and ``row_lost`` (1/true) or
    ``state`` (``lost``) marking frames without a row — ``cropline offset``'s ``offsets.csv`` reads as it is."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such offsets CSV", path=path, field="--offsets")
    _check_text_csv(path)
    with path.open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.DictReader(fh)
        cols = [c.strip() for c in (reader.fieldnames or [])]
        if "offset_mm" not in cols:
            raise InputError(f"needs an offset_mm column; found {cols}", path=path, line=1,
                             hint="write it with `cropline offset ... --out DIR` (offsets.csv)")
        time_col = next((c for c in _TIME_COLUMNS if c in cols), None)
        if time_col is None and frame_rate_hz is None:
            raise InputError(f"has no time column ({', '.join(_TIME_COLUMNS)}); pass the frame rate",
                             path=path, line=1, hint="--offsets-fps 30")
        lost_col = next((c for c in _LOST_COLUMNS if c in cols), None)
        t, off, head, conf, lat = [], [], [], [], []
        for i, row in enumerate(reader):
            row = {k.strip(): (v or "").strip() for k, v in row.items() if k is not None}
            line = i + 2
            if time_col:
                tt = _offsets_cell(row, time_col, path, line, missing=None)
            else:
                tt = (_offsets_cell(row, "frame", path, line, missing=None) if "frame" in row else i) / frame_rate_hz
            value = _offsets_cell(row, "offset_mm", path, line, missing=math.nan)
            c = _offsets_cell(row, "confidence", path, line, missing=1.0)
            h = _offsets_cell(row, "heading_deg", path, line, missing=math.nan)
            lt = _offsets_cell(row, "t_total_ms", path, line, missing=math.nan) / 1000.0
            if lost_col and row.get(lost_col, "").lower() in ("1", "true", "yes"):
                value = math.nan
            if row.get("state", "").lower() in _LOST_STATES:
                value = math.nan
            t.append(tt)
            off.append(value)
            head.append(h)
            conf.append(c)
            lat.append(lt)
    if len(t) < 2:
        raise InputError("needs at least two offset rows", path=path)
    time = np.asarray(t, dtype=np.float64)
    if np.any(np.diff(time) <= 0):
        bad = int(np.argmax(np.diff(time) <= 0)) + 3
        raise InputError("time does not increase", path=path, line=bad)
    return MeasuredOffsets(time_s=time - time[0], offset_mm=np.asarray(off), heading_deg=np.asarray(head),
                           confidence=np.asarray(conf), latency_s=np.asarray(lat))


def _check_text_csv(path: Path, sniff_bytes: int = 64 * 1024) -> None:
    """Refuse a binary file given as a CSV, naming the file and the line of the first binary byte."""
    with path.open("rb") as fh:
        head = fh.read(sniff_bytes)
    bad = head.find(b"\0")
    if bad < 0:
        try:
            head.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            bad = exc.start if exc.start < len(head) - 4 else -1  # a multibyte character cut by the sniff is fine
    if bad >= 0:
        raise InputError("not a text CSV file (binary content)", path=path, line=head[:bad].count(b"\n") + 1,
                         field="--offsets")


def _offsets_cell(row: dict[str, str], column: str, path: Path, line: int, *, missing: float | None) -> float:
    """A number from ``column``: empty or ``nan`` is ``missing`` (refused where ``None``), infinity is refused."""
    text = row.get(column) or ""
    if text.lower() in ("", "nan"):
        if missing is None:
            raise InputError("empty cell; a time is needed on every row", path=path, line=line, field=column)
        return missing
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{text[:30]!r} is not a number", path=path, line=line, field=column) from None
    if not math.isfinite(value):
        raise InputError(f"{text!r} is not a finite number (leave the cell empty for no value)", path=path,
                         line=line, field=column)
    return value


def path_from_measured(measured: MeasuredOffsets, field: FieldConfig, smooth_s: float = 1.0) -> FieldPath:
    """A field path whose zero-shift offset at ``x = V·t`` is the recorded offset, smoothed over ``smooth_s``.

    A real recording has no ground truth; this takes the smoothed stream as the truth and its frame-to-frame
    scatter as the perception noise, so the simulated implement is scored against the row the pipeline saw. The
    row is straight (0) and the tractor's path carries the recorded offset; its heading follows the path.
    """
    ok = np.isfinite(measured.offset_mm)
    if ok.sum() < 2:
        raise InputError("the offsets CSV has fewer than two valid offsets", field="--offsets")
    v = field.speed_mps
    x_seen = measured.time_s[ok] * v
    half = max(int(round(smooth_s / max(np.median(np.diff(measured.time_s)), 1e-6) / 2)), 0)
    vals = measured.offset_mm[ok]
    smooth = np.array([np.median(vals[max(i - half, 0):i + half + 1]) for i in range(len(vals))])
    length = max(field.run_length_m, float(x_seen[-1])) + field.lookahead_mm / 1000.0 + 1.0
    x = np.arange(0.0, length + PATH_STEP_M, PATH_STEP_M)
    y = np.interp(x, x_seen, smooth)
    heading = np.arctan(np.gradient(y, x * 1000.0))
    return FieldPath(x_m=x, y_tractor_mm=y, heading_rad=heading, y_row_mm=np.zeros_like(x))
