"""Closed-loop simulation on a desk: a field run with the first paper's rig, and the second paper's step test.

A field run (:func:`run_field`) wires the real pieces together, with only the world and the hardware modelled:

    field path + perception model (or a recorded CSV)  →  host: delay compensation (Eq. 12 or by ground)
      →  OffsetMessage frames through the real encoder / in-memory link / streaming decoder
      →  :class:`~cropline.control.controller.CylinderController` (watchdog, PID, relay mapping)
      →  :class:`~cropline.sim.plant.RelayCylinderPlant` → implement offset from the row

and scores it as the paper does (Eq. 13 accuracy with d and d_i the implement's offset at the start and the end;
Eq. 14/15 response time over every correction action, unsettled actions and runs counted) plus what a user needs:
tracking RMSE / p95 and the % of plants within the hoe's ±20 mm at the plants, and valve openings per minute. The plant is integrated at 1 kHz, the controller runs at its period, frames
arrive at the perception's frame rate after its latency, and the link adds the UART transfer time.

Six loops are predefined (:data:`LOOPS`); all drive the same valve and cylinder (the speed-source
:class:`~cropline.sim.plant.RelayCylinderPlant`, or the force-based :class:`~cropline.sim.plant.SideShiftPlant`
with friction, soil load, relief and centre type when ``cylinder`` is a :class:`~cropline.sim.plant.SideShiftConfig`):

- ``paper``: the paper's loop as far as it is described — PID Kp 6.82 / Ki 0.35 / Kd 0.04 on mm, relays with a
  plain 10 % deadband, every frame's raw offset held for Eq. 12's ``T_w = D/V − T_s`` with a fixed ``T_s``.
- ``ground``: offsets scheduled by travelled distance (odometry, each frame's own latency) and smoothed over a
  window of seen ground around the implement (1.5 s of travel, 0.5–4 m) by a robust line fit — zero lag, because
  that ground was seen ``D`` earlier; the first seen ground stands in for the unseen start.
- ``best``: the row line extended back to the implement and Kalman-filtered
  (:class:`~cropline.sim.tracker.OffsetTracker`), predicted to the moment the command acts. It needs a
  straight row over the look-ahead but not a straight-driving tractor, which is why it beats ``ground`` when the
  tractor yaws (the ``drift`` scenario).

- ``world``: each frame's seen row point placed in a field frame with the host's dead-reckoned pose (odometry +
  yaw gyro), smoothed over a ground window, read back when the implement gets there — right on curves, under
  yaw and with a rigid implement's swing; before the implement reaches seen ground it falls back on the tracker.
- ``gnss``: the GNSS cross-track error of the implement from the mapped line alone (no camera);
  ``fusion``: ``world`` blended with GNSS by :class:`~cropline.gnss.fusion.OffsetFusion`.

``ground``, ``best``, ``world``, ``gnss`` and ``fusion`` share a controller tuned on cylinder step responses alone: PID Kp 6.82, Ki 0, Kd 0.34 (the
derivative brakes ~50 ms early, covering the valve's switch-off delay and the rod's coasting), relay hysteresis
7 % on / 1 % off, 20 ms minimum pulse, 50 ms neutral before reversing, and PWM (100 ms period) below 40 % so that
the last millimetres are crept up on instead of overshot.

The step test lives in :mod:`cropline.sim.steptest`; injected faults and their checks in
:mod:`cropline.sim.faults`.

This is a model, not the field: the soil, the tractor's hitch play, the hydraulics' temperature and the real
perception's failure modes are only as good as the stated assumptions in :mod:`cropline.sim.plant` and
:mod:`cropline.sim.field`.
"""

from __future__ import annotations

import heapq
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from cropline.control.controller import ControllerConfig, CylinderController
from cropline.control.delay import OffsetScheduler, actuation_delay_s
from cropline.control.pid import PidConfig
from cropline.control.protocol import OffsetFlags, OffsetMessage
from cropline.control.transport import memory_pair
from cropline.control.valve import RelayConfig
from cropline.errors import InputError
from cropline.sim.faults import Fault, FaultCheck, check_fault
from cropline.sim.field import (
    FieldConfig,
    FieldPath,
    MeasuredOffsets,
    PerceptionConfig,
    make_path,
    path_from_measured,
    speed_profile,
)
from cropline.sim.metrics import (
    RESPONSE_BAND_MM,
    alignment_accuracy,
    correction_actions,
    mean_response_s,
    response_time_s,
    switch_count,
    tracking_stats,
    within_band_pct,
)
from cropline.sim.plant import CylinderConfig, RelayCylinderPlant, SideShiftConfig, SideShiftPlant
from cropline.sim.tracker import MultiModelTracker, OffsetTracker, TrackerConfig

log = logging.getLogger(__name__)

PLANT_DT_S = 0.001
#: UART time of one 33-byte offset frame at 115 200 baud, 10 bits per byte.
LINK_LATENCY_S = 33 * 10 / 115_200
#: A setpoint change of at least this much starts a "correction" for the response-time statistics, mm.
CORRECTION_THRESHOLD_MM = 5.0
#: Confidence the perception model reports for a good frame.
GOOD_CONFIDENCE = 0.9
#: Longest field run simulated: 2 h of simulated time at the nominal speed (a 20 m run needs ≥ 10 m/h).
MAX_SIM_DURATION_S = 7200.0
#: Most plant steps (1 ms each) or perception frames one run may need; the time base is allocated up front for
#: the slowest speed variation (twice the nominal duration), about 80 MB per 10 million steps.
MAX_SIM_STEPS = 10_000_000


DELAY_MODES = ("none", "eq12", "ground", "tracker", "world", "gnss", "fusion")


@dataclass(frozen=True)
class HostConfig:
    """What the vision computer does between "offset ready" and "frame sent".

    Attributes:
        delay: ``"none"`` (send at once), ``"eq12"`` (hold each offset ``T_w = D/V − T_s``; V the measured speed
            now, T_s the fixed ``assumed_latency_s``), ``"ground"`` (schedule by odometry with
            :class:`~cropline.control.delay.OffsetScheduler`, using each frame's own measured latency) or
            ``"tracker"`` (the row line extended back to the implement, filtered by
            :class:`~cropline.sim.tracker.OffsetTracker` and predicted to when the command acts).
        tracker: the tracker's noise model (``tracker`` only).
        tracker_models: several ``heading_process`` values: run a
            :class:`~cropline.sim.tracker.MultiModelTracker` over them (empty: one tracker).
        assumed_latency_s: T_s for ``eq12``.
        window_s, min_window_mm, max_window_mm: the scheduler's ground window is the distance driven in
            ``window_s`` at the measured speed, clipped to [min, max] mm (``ground`` only; 0 s: no smoothing).
        fit, reject_k, extrapolate: the scheduler's estimator (see :class:`~cropline.control.delay.OffsetScheduler`).
        odometry_error: relative error of the host's speed / distance measurement (wheel slip).
        row_lost_policy: ``"at_ground"`` — flag ROW_LOST once the implement has gone ``max(max_gap_mm,
            V·max_gap_s)`` without a usable frame for its position (``ground``: over unseen ground; ``tracker``:
            since the last good frame); ``"immediate"`` — flag it as soon as the camera loses the row.
        max_gap_mm, max_gap_s: see ``row_lost_policy``.
        gyro_bias_dps, gyro_walk_dps: ``world`` only — the host dead-reckons its pose from odometry and a yaw
            gyro; the residual bias (°/s, chosen: 0.002 °/s = 7 °/h, a calibrated MEMS gyro) and angle random walk
            (°/s per √s) of that gyro.
        gnss_sigma_mm, gnss_map_sigma_mm, gnss_map_length_m, gnss_latency_s: ``gnss`` / ``fusion`` — the
            receiver's white error (±25 mm at 2σ: the second paper's ±2.5 cm), the row's deviation from the
            mapped line (a Gauss–Markov in distance, chosen 15 mm over 20 m; plus the row's own waves, which no
            map knows), and the fix latency (chosen 50 ms).

    ``world`` mode: each frame's seen row point is placed in a field frame with the host's dead-reckoned pose,
    smoothed over a ground window like ``ground``, and read back when the implement gets there as the implement's
    (dead-reckoned) position minus the row's — right on curves, under yaw and with a rigid implement's swing,
    where ``tracker`` (a straight row over the look-ahead) and ``ground`` (a straight-driving tractor) are not.
    """

    delay: str = "eq12"
    assumed_latency_s: float = 0.15
    window_s: float = 0.0
    min_window_mm: float = 0.0
    max_window_mm: float = 4000.0
    fit: str = "mean"
    reject_k: float = 0.0
    extrapolate: bool = False
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    tracker_models: tuple[float, ...] = ()
    odometry_error: float = 0.02
    row_lost_policy: str = "at_ground"
    max_gap_mm: float = 500.0
    max_gap_s: float = 0.35
    gyro_bias_dps: float = 0.002
    gyro_walk_dps: float = 0.001
    gnss_sigma_mm: float = 12.5
    gnss_map_sigma_mm: float = 15.0
    gnss_map_length_m: float = 20.0
    gnss_latency_s: float = 0.05

    def __post_init__(self) -> None:
        if self.delay not in DELAY_MODES:
            raise InputError(f"host delay mode {self.delay!r} is not one of {', '.join(DELAY_MODES)}", field="delay")
        if self.row_lost_policy not in ("at_ground", "immediate"):
            raise InputError(f"row_lost_policy {self.row_lost_policy!r} is not at_ground or immediate")


@dataclass(frozen=True)
class LoopConfig:
    """A complete loop: host behaviour + controller."""

    name: str
    host: HostConfig
    controller: ControllerConfig


PAPER_LOOP = LoopConfig(
    name="paper",
    host=HostConfig(delay="eq12"),
    controller=ControllerConfig(pid=PidConfig(), relay=RelayConfig(on_pct=10.0, off_pct=10.0)),
)
GROUND_LOOP = LoopConfig(
    name="ground",
    host=HostConfig(delay="ground", window_s=1.5, min_window_mm=500.0, max_window_mm=4000.0, fit="linear",
                    reject_k=3.0, extrapolate=True),
    controller=ControllerConfig(
        pid=PidConfig(kp=6.82, ki=0.0, kd=0.34, derivative_filter_s=0.02),
        relay=RelayConfig(on_pct=7.0, off_pct=1.0, min_pulse_s=0.02, min_neutral_s=0.05, pwm_full_pct=40.0,
                          pwm_period_s=0.1),
    ),
)
BEST_LOOP = LoopConfig(name="best", host=HostConfig(delay="tracker"), controller=GROUND_LOOP.controller)
WORLD_LOOP = LoopConfig(
    name="world",
    host=HostConfig(delay="world", window_s=0.6, min_window_mm=300.0, max_window_mm=2500.0, fit="linear",
                    reject_k=3.0, extrapolate=True),
    controller=GROUND_LOOP.controller)
GNSS_LOOP = LoopConfig(name="gnss", host=HostConfig(delay="gnss"), controller=GROUND_LOOP.controller)
FUSION_LOOP = LoopConfig(name="fusion", host=replace(WORLD_LOOP.host, delay="fusion"),
                         controller=GROUND_LOOP.controller)
LOOPS: dict[str, LoopConfig] = {"paper": PAPER_LOOP, "ground": GROUND_LOOP, "best": BEST_LOOP, "world": WORLD_LOOP,
                                "gnss": GNSS_LOOP, "fusion": FUSION_LOOP}


@dataclass(frozen=True)
class FieldRun:
    """One simulated run, recorded at the control period.

    Attributes:
        time_s, x_m: shape ``(N,)``, time and implement position along the row.
        offset_mm: shape ``(N,)``, the implement's true offset from the row (positive: right).
        position_mm, velocity_mm_s: shape ``(N,)``, true cylinder extension and rod speed.
        setpoint_mm: shape ``(N,)``, the controller's setpoint (NaN before the first offset).
        valve: shape ``(N,)``, valve command −1/0/1.
        faults: shape ``(N,)``, watchdog fault bits.
        sent_s, sent_offset_mm: shape ``(M,)``, when each frame left the host and its offset.
        plant_x_m, plant_offset_mm: the implement's offset sampled at each plant (every plant_spacing).
        accuracy: Eq. 13's ``A = 1 − d_i/d`` with ``d`` = |implement offset| at the start, ``d_i`` at the end.
        response_s: the FIRST correction's response (kept for comparison; not the paper's Eq. 14).
        corrections: every correction action (:func:`~cropline.sim.metrics.correction_actions`).
        response_mean_s: Eq. 14's ``T̄_i``, the mean of ``t_i`` over the actions that completed (NaN: none).
        corrections_done, corrections_unsettled: actions that completed / that never came to rest.
        rmse_mm, p95_mm, within_band_pct: tracking scores at the plants after the first correction.
        switches, openings_per_min: valve openings in the run and per minute of it.
        settled_s: when the first correction settled (tracking stats count plants after it).
        spool: shape ``(N,)``, the spool's actual position −1..1 (after the switching delay and lag).
        events: watchdog log lines ``(time_s, text)``; fault_checks: one per injected fault.
        frames_sent, frames_dropped, decoder_errors: link counters.
    """

    loop: str
    speed_kmh: float
    seed: int
    time_s: np.ndarray
    x_m: np.ndarray
    offset_mm: np.ndarray
    position_mm: np.ndarray
    velocity_mm_s: np.ndarray
    setpoint_mm: np.ndarray
    valve: np.ndarray
    faults: np.ndarray
    sent_s: np.ndarray
    sent_offset_mm: np.ndarray
    plant_x_m: np.ndarray
    plant_offset_mm: np.ndarray
    initial_offset_mm: float
    final_offset_mm: float
    accuracy: float
    response_s: float
    response_mean_s: float
    settled_s: float
    rmse_mm: float
    p95_mm: float
    switches: int
    events: tuple[tuple[float, str], ...]
    fault_checks: tuple[FaultCheck, ...]
    frames_sent: int
    frames_dropped: int
    decoder_errors: int
    corrections: tuple = ()
    corrections_done: int = 0
    corrections_unsettled: int = 0
    within_band_pct: float = math.nan
    openings_per_min: float = math.nan
    spool: np.ndarray | None = None


@dataclass(frozen=True)
class _Frame:
    capture_s: float
    ready_s: float
    offset_mm: float
    heading_deg: float
    confidence: float
    row_lost: bool
    seq: int


def _frames(field_cfg: FieldConfig, perception: PerceptionConfig, path: FieldPath, time_s: np.ndarray,
            x_true_m: np.ndarray, speed: np.ndarray, faults: Sequence[Fault], measured: MeasuredOffsets | None,
            rng: np.random.Generator) -> list[_Frame]:
    """Every frame the perception delivers: capture time, ready time, offset (NaN if lost), confidence."""
    end = time_s[-1]
    if measured is not None:
        captures = measured.time_s[measured.time_s <= end]
        at_view = measured.offset_at_view_mm(field_cfg.lookahead_mm)
    else:
        captures = np.arange(0.0, end, 1.0 / perception.frame_rate_hz)
    frames = []
    sampler = None
    if perception.error_model is not None and measured is None:
        from cropline.sim.noise import NoiseSampler

        sampler = NoiseSampler(perception.error_model, rng)
    for k, tc in enumerate(captures):
        i = min(int(round(tc / PLANT_DT_S)), len(time_s) - 1)
        latency = max(perception.latency_s + rng.normal(0.0, perception.latency_jitter_s), 0.01)
        if measured is not None:
            value = float(at_view[k])
            heading = float(measured.heading_deg[k])
            if math.isfinite(measured.latency_s[k]):
                latency = float(measured.latency_s[k])
            conf = float(measured.confidence[k])
            lost = not math.isfinite(value)
        elif sampler is not None:
            lost = sampler.lost()
            true = path.camera_offset_mm(x_true_m[i], field_cfg.lookahead_mm)
            value = true + sampler.error_mm(float(x_true_m[i]), float(tc), float(speed[i]), true)
            heading = path.camera_heading_deg(x_true_m[i], field_cfg.lookahead_mm) + sampler.heading_error_deg()
            conf = GOOD_CONFIDENCE
        else:
            lost = rng.random() < perception.row_lost_probability
            value = path.camera_offset_mm(x_true_m[i], field_cfg.lookahead_mm)
            value += rng.normal(0.0, perception.noise_at(speed[i]))
            heading = path.camera_heading_deg(x_true_m[i], field_cfg.lookahead_mm)
            heading += rng.normal(0.0, perception.heading_noise_at(speed[i]))
            if rng.random() < perception.outlier_probability:
                value += rng.normal(0.0, perception.outlier_mm)
            conf = GOOD_CONFIDENCE
        for f in faults:
            if f.active(tc):
                if f.kind == "rowlost":
                    lost = True
                elif f.kind == "beyond" and not lost:
                    value += f.value_mm
        if lost:
            value, conf = math.nan, 0.0
        frames.append(_Frame(capture_s=float(tc), ready_s=float(tc + latency), offset_mm=value,
                             heading_deg=heading if not lost else math.nan, confidence=conf, row_lost=lost, seq=k))
    frames.sort(key=lambda fr: fr.ready_s)
    return frames


def _host_pose(host: HostConfig, path: FieldPath, time_s: np.ndarray, x_true_m: np.ndarray, speed: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The host's dead-reckoned axle lateral position (mm) and heading (rad) at every plant step, shape ``(N,)``:
    the truth plus the error of integrating a yaw gyro (bias + angle random walk) and odometry."""
    y_true = np.interp(x_true_m, path.x_m, path.y_tractor_mm)
    psi_true = np.interp(x_true_m, path.x_m, path.heading_rad)
    n = len(time_s)
    walk = np.cumsum(rng.normal(0.0, math.radians(host.gyro_walk_dps) * math.sqrt(PLANT_DT_S), n))
    d_psi = math.radians(host.gyro_bias_dps) * time_s + walk
    d_y = np.cumsum(speed * 1000.0 * PLANT_DT_S * np.sin(d_psi))
    # odometry scales the whole dead-reckoned displacement, lateral as well as along the track; the scale then
    # cancels between a row point and the implement reaching it (only ~scale·D²/2R is left on a curve)
    scale = 1.0 + host.odometry_error
    return scale * (y_true + d_y), psi_true + d_psi


def _gnss_xte(host: HostConfig, path: FieldPath, x_true_m: np.ndarray, field_cfg: FieldConfig,
              rng: np.random.Generator):
    """A function ``xte(i) -> mm``: the GNSS cross-track error of the implement's zero-shift point from the mapped
    line at plant step ``i`` (positive right): truth relative to the row, plus the row's deviation from the map
    (the row's own waves + a Gauss–Markov in distance) and the receiver's white error."""
    x = path.x_m
    a = math.exp(-(x[1] - x[0]) / host.gnss_map_length_m)
    drive = rng.normal(0.0, host.gnss_map_sigma_mm * math.sqrt(1 - a * a), x.size)
    gm = np.empty_like(x)
    acc = rng.normal(0.0, host.gnss_map_sigma_mm)
    for k in range(x.size):
        acc = a * acc + drive[k]
        gm[k] = acc
    curve = x * x * 1000.0 / (2.0 * field_cfg.row_radius_m) if field_cfg.row_radius_m else np.zeros_like(x)
    row_minus_map = path.y_row_mm - curve + gm
    zero_shift = path.y_implement_mm - path.y_row_mm

    def xte(i: int) -> float:
        xi = x_true_m[i]
        return float(np.interp(xi, x, zero_shift) + np.interp(xi, x, row_minus_map)
                     + rng.normal(0.0, host.gnss_sigma_mm))

    return xte


def _host_sends(frames: list[_Frame], host: HostConfig, field_cfg: FieldConfig, time_s: np.ndarray,
                x_true_m: np.ndarray, speed: np.ndarray, faults: Sequence[Fault], path: FieldPath | None = None,
                rng: np.random.Generator | None = None) -> list[tuple[float, OffsetMessage]]:
    """(send time, message) for every frame the host sends, in send order."""
    D = field_cfg.lookahead_mm
    scale = 1.0 + host.odometry_error
    rng = rng if rng is not None else np.random.default_rng(0)
    lever = path.lever_mm if path is not None else 0.0
    if host.delay in ("world", "fusion"):
        y_est, psi_est = _host_pose(host, path, time_s, x_true_m, speed, rng)
    if host.delay in ("gnss", "fusion"):
        from cropline.gnss.fusion import FusionConfig, OffsetFusion

        xte = _gnss_xte(host, path, x_true_m, field_cfg, rng)
        fusion = OffsetFusion(FusionConfig(gnss_sigma_mm=host.gnss_sigma_mm))

    def idx(t: float) -> int:
        return min(max(int(round(t / PLANT_DT_S)), 0), len(time_s) - 1)

    sends: list[tuple[float, OffsetMessage]] = []
    sched = OffsetScheduler(D, fit=host.fit, reject_k=host.reject_k, extrapolate=host.extrapolate)
    tracker = (MultiModelTracker(D, host.tracker_models, host.tracker) if host.tracker_models
               else OffsetTracker(D, host.tracker))

    def max_gap(v_mps: float) -> float:
        return max(host.max_gap_mm, v_mps * host.max_gap_s * 1000.0)

    last_seen_ground = -math.inf
    for fr in frames:
        i_now = idx(fr.ready_s)
        v_meas = speed[i_now] * scale
        msg_offset, flags, conf = fr.offset_mm, OffsetFlags(0), fr.confidence
        delay_s = 0.0
        if host.delay == "ground":
            odo_capture = x_true_m[idx(fr.capture_s)] * scale
            if not fr.row_lost:
                sched.push(fr.offset_mm, capture_odometer_m=odo_capture, capture_time_s=fr.capture_s)
            odo_act = x_true_m[i_now] * scale + v_meas * LINK_LATENCY_S
            window_mm = min(max(v_meas * host.window_s * 1000.0, host.min_window_mm), host.max_window_mm)
            due = sched.query(odo_act, window_mm=window_mm if host.window_s > 0 else 0.0)
            # the implement is over ground whose row nobody saw: a gap longer than the tolerance is a lost row
            unseen = due is None or due.gap_m * 1000.0 > max_gap(v_meas)
            lost_now = fr.row_lost if host.row_lost_policy == "immediate" else unseen
            if lost_now or due is None:
                msg_offset, flags, conf = math.nan, OffsetFlags.ROW_LOST, 0.0
            else:
                msg_offset, conf = due.offset_mm, max(conf, GOOD_CONFIDENCE)
        elif host.delay in ("world", "fusion"):
            i_cap = idx(fr.capture_s)
            odo_capture = x_true_m[i_cap] * scale
            odo_act = x_true_m[i_now] * scale + v_meas * LINK_LATENCY_S
            if not fr.row_lost:  # the row's lateral position in the field frame, D ahead of the implement
                row_world = y_est[i_cap] + (D - lever) * math.tan(psi_est[i_cap]) - fr.offset_mm
                sched.push(row_world, capture_odometer_m=odo_capture, capture_time_s=fr.capture_s)
                tracker.update(odometer_m=odo_capture, offset_mm=fr.offset_mm, heading_deg=fr.heading_deg)
            window_mm = min(max(v_meas * host.window_s * 1000.0, host.min_window_mm), host.max_window_mm)
            due = sched.query(odo_act, window_mm=window_mm if host.window_s > 0 else 0.0)
            unseen = due is None or due.gap_m * 1000.0 > max_gap(v_meas)
            y_imp_now = y_est[i_now] - lever * math.tan(psi_est[i_now])
            vision = math.nan if (due is None or unseen) else y_imp_now - due.offset_mm
            if due is None or due.extrapolated:  # ground not reached yet (start of a run): the row line extended
                vision = tracker.predict(odometer_m=odo_act)
                unseen = not math.isfinite(vision)
            if host.delay == "fusion":
                i_fix = idx(fr.ready_s - host.gnss_latency_s)
                fusion.update_gnss(fr.ready_s, xte(i_fix))
                fusion.update_vision(fr.ready_s, vision)
                est = fusion.estimate(fr.ready_s)
                vision = est.offset_mm if est.gnss_age_s <= 1.0 or math.isfinite(vision) else math.nan
                unseen = not math.isfinite(vision)
            lost_now = unseen
            if host.delay == "world" and host.row_lost_policy == "immediate":
                lost_now = fr.row_lost
            if lost_now or not math.isfinite(vision):
                msg_offset, flags, conf = math.nan, OffsetFlags.ROW_LOST, 0.0
            else:
                msg_offset, conf = vision, max(conf, GOOD_CONFIDENCE)
        elif host.delay == "gnss":
            msg_offset = xte(idx(fr.ready_s - host.gnss_latency_s))
            flags, conf = OffsetFlags(0), GOOD_CONFIDENCE
        elif host.delay == "tracker":
            odo_capture = x_true_m[idx(fr.capture_s)] * scale
            odo_act = x_true_m[i_now] * scale + v_meas * LINK_LATENCY_S
            if not fr.row_lost:
                tracker.update(odometer_m=odo_capture, offset_mm=fr.offset_mm, heading_deg=fr.heading_deg)
                last_seen_ground = odo_act
            estimate = tracker.predict(odometer_m=odo_act)
            gap_mm = (odo_act - last_seen_ground) * 1000.0
            lost_now = fr.row_lost if host.row_lost_policy == "immediate" else gap_mm > max_gap(v_meas)
            if lost_now or not math.isfinite(estimate):
                msg_offset, flags, conf = math.nan, OffsetFlags.ROW_LOST, 0.0
            else:
                msg_offset, conf = estimate, max(conf, GOOD_CONFIDENCE)
        else:
            if fr.row_lost:
                flags = OffsetFlags.ROW_LOST
            if host.delay == "eq12":
                delay_s = actuation_delay_s(D, v_meas, host.assumed_latency_s).wait_s
                if not math.isfinite(delay_s):
                    continue
        send_s = fr.ready_s + delay_s
        for f in faults:
            if f.active(send_s) and f.kind == "nan":
                msg_offset, flags = math.nan, OffsetFlags(0)
        if any(f.active(send_s) and f.kind == "stop" for f in faults):
            continue
        sends.append((send_s, OffsetMessage(offset_mm=msg_offset, heading_deg=0.0, confidence=conf,
                                            speed_mps=min(v_meas, 65.0), seq=fr.seq % 2**32,
                                            timestamp_s=fr.capture_s, flags=flags)))
    sends.sort(key=lambda s: s[0])
    return sends


def check_run_bounds(field_cfg: FieldConfig, perception: PerceptionConfig | None = None,
                     run_length_m: float | None = None) -> None:
    """Raise InputError when one run of ``field_cfg`` would exceed :data:`MAX_SIM_DURATION_S` of simulated time,
    or :data:`MAX_SIM_STEPS` plant steps or perception frames (e.g. ``--speeds 0.0001``: 20 m at 0.1 m/h is 200 h).

    ``run_length_m`` overrides the field's (a recorded run's length).
    """
    perception = perception or PerceptionConfig()
    length = field_cfg.run_length_m if run_length_m is None else run_length_m
    v = field_cfg.speed_mps
    if not (math.isfinite(length) and length >= 0):
        raise InputError(f"run length {length!r} m is not a finite distance >= 0", field="--run-length-m")
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"speed {field_cfg.speed_kmh!r} km/h is not a finite speed > 0", field="--speeds")
    duration = length / v
    if duration > MAX_SIM_DURATION_S:
        raise InputError(f"a {length:g} m run at {field_cfg.speed_kmh:g} km/h lasts {duration:.4g} s of simulated "
                         f"time, more than the {MAX_SIM_DURATION_S:g} s (2 h) a run may last",
                         field="--speeds", hint="raise the speed or shorten --run-length-m")
    steps = (length / (v * 0.5) + 1.0) / PLANT_DT_S  # the time base run_field allocates
    if steps > MAX_SIM_STEPS:
        raise InputError(f"a {length:g} m run at {field_cfg.speed_kmh:g} km/h needs {steps:.4g} plant steps of "
                         f"{PLANT_DT_S * 1000:g} ms, more than the {MAX_SIM_STEPS:g} a run may take",
                         field="--speeds", hint="raise the speed or shorten --run-length-m")
    rate = perception.frame_rate_hz
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"perception frame rate {rate!r} Hz is not a finite rate > 0", field="--fps")
    frames = rate * steps * PLANT_DT_S
    if frames > MAX_SIM_STEPS:
        raise InputError(f"{rate:g} Hz over {steps * PLANT_DT_S:.4g} s is {frames:.4g} perception frames, more than "
                         f"the {MAX_SIM_STEPS:g} a run may take", field="--fps")


def run_field(field_cfg: FieldConfig, loop: LoopConfig = PAPER_LOOP, *, perception: PerceptionConfig | None = None,
              cylinder: CylinderConfig | SideShiftConfig | None = None, seed: int = 0, faults: Sequence[Fault] = (),
              measured: MeasuredOffsets | None = None, flow_scatter: float = 0.05,
              path: FieldPath | None = None) -> FieldRun:
    """Simulate one run of ``field_cfg`` with ``loop``; ``measured`` replaces the perception model and the path.

    ``flow_scatter`` is the run-to-run relative spread of the cylinder's speed (oil temperature, engine rpm);
    ``path`` replaces the generated tractor path and row (it must reach ``run_length_m + D``). ``cylinder``: a
    :class:`~cropline.sim.plant.CylinderConfig` (speed-source relay cylinder, the issue-8 model) or a
    :class:`~cropline.sim.plant.SideShiftConfig` (forces: friction, stick-slip, soil side load, relief, centre
    type, relay or proportional valve — with a proportional valve the loop's controller must be one too).

    Raises:
        InputError: the run would exceed the bounds of :func:`check_run_bounds`.
    """
    perception = perception or PerceptionConfig()
    cylinder = cylinder or CylinderConfig()
    if measured is None:  # a recorded run is checked once its length is known, below
        check_run_bounds(field_cfg, perception)
    rng = np.random.default_rng(seed)
    if path is None:
        path = path_from_measured(measured, field_cfg) if measured is not None else make_path(field_cfg, rng)
    run_length = field_cfg.run_length_m
    if measured is not None:
        run_length = min(float(measured.time_s[-1]) * field_cfg.speed_mps, path.x_m[-1] - field_cfg.lookahead_mm / 1000)
        check_run_bounds(field_cfg, perception, run_length)
    # time base long enough to cover the run at the slowest speed variation
    max_duration = run_length / (field_cfg.speed_mps * 0.5) + 1.0
    speed = speed_profile(field_cfg, max_duration, PLANT_DT_S, rng)
    x_true = np.concatenate(([0.0], np.cumsum(speed[:-1]) * PLANT_DT_S))
    n_steps = int(np.searchsorted(x_true, run_length)) + 1
    n_steps = min(n_steps, len(x_true))
    time_s = np.arange(n_steps) * PLANT_DT_S
    x_true = x_true[:n_steps]
    speed = speed[:n_steps]

    frames = _frames(field_cfg, perception, path, time_s, x_true, speed, faults, measured, rng)
    sends = _host_sends(frames, loop.host, field_cfg, time_s, x_true, speed, faults, path=path,
                        rng=np.random.default_rng([seed, 7]))

    ctrl_cfg = loop.controller
    ctrl_cfg = replace(ctrl_cfg, watchdog=replace(ctrl_cfg.watchdog, stroke_min_mm=0.0, stroke_max_mm=cylinder.stroke_mm))
    controller = CylinderController(ctrl_cfg, log_events=False)
    scatter = float(1.0 + rng.normal(0.0, flow_scatter))
    side_shift = isinstance(cylinder, SideShiftConfig)
    plant = SideShiftPlant(cylinder, speed_scale=scatter) if side_shift else RelayCylinderPlant(cylinder,
                                                                                                speed_scale=scatter)
    if side_shift:  # the soil's side load along the run: a Gauss–Markov in distance, per plant step
        soil_rng = np.random.default_rng([seed, 11])
        step_m = float(np.mean(np.diff(x_true))) if n_steps > 1 else 0.0
        a_soil = math.exp(-step_m / cylinder.soil_load_length_m)
        kicks = soil_rng.normal(0.0, cylinder.soil_load_sigma_n * math.sqrt(1 - a_soil * a_soil), n_steps)
        soil = np.empty(n_steps)
        acc = soil_rng.normal(0.0, cylinder.soil_load_sigma_n)
        for k in range(n_steps):
            acc = a_soil * acc + kicks[k]
            soil[k] = acc
        soil += cylinder.soil_load_mean_n
    host_end, ctrl_end = memory_pair()
    centre = cylinder.centre_mm
    period_steps = max(int(round(ctrl_cfg.period_s / PLANT_DT_S)), 1)

    arrivals = [(s + LINK_LATENCY_S, k, m) for k, (s, m) in enumerate(sends)]
    heapq.heapify(arrivals)
    rec = {k: [] for k in ("t", "x", "off", "pos", "vel", "sp", "valve", "faults", "spool")}
    sent_s, sent_off = [], []
    command = 0
    # the implement's offset at zero shift at every plant step, computed once
    zero_shift = np.interp(x_true, path.x_m, path.y_implement_mm) - np.interp(x_true, path.x_m, path.y_row_mm)
    for i in range(n_steps):
        t = i * PLANT_DT_S
        while arrivals and arrivals[0][0] <= t:
            _, _, msg = heapq.heappop(arrivals)
            plugged = not any(f.kind == "unplug" and f.active(t) for f in faults)
            if plugged:
                host_end.plug()
            else:
                host_end.unplug()
            if host_end.send(msg):
                sent_s.append(t - LINK_LATENCY_S)
                sent_off.append(msg.offset_mm)
        if i % period_steps == 0:
            controller.receive(ctrl_end.receive(), t)
            result = controller.tick(t, plant.measure(rng))
            command = float(result.valve_command)
            rec["t"].append(t)
            rec["x"].append(x_true[i])
            rec["off"].append(zero_shift[i] + (plant.position_mm - centre))
            rec["pos"].append(plant.position_mm)
            rec["vel"].append(plant.velocity_mm_s)
            rec["sp"].append(result.setpoint_mm)
            rec["valve"].append(command)
            rec["faults"].append(int(result.verdict.faults))
            rec["spool"].append(plant.spool_position if side_shift else float(plant._spool))
        if side_shift:
            plant.side_load_n = soil[i]
        plant.step(command if side_shift else int(command), PLANT_DT_S)
    arr = {k: np.asarray(v, dtype=np.float64) for k, v in rec.items()}
    events = tuple((e.time_s, e.reason) for e in controller.watchdog.events)
    return _score(loop, field_cfg, seed, arr, np.asarray(sent_s), np.asarray(sent_off), path, centre, events,
                  faults, ctrl_cfg, host_end, ctrl_end)


def _camera_delay_s(host: HostConfig, field_cfg: FieldConfig) -> float:
    """Earliest time after capture at which a camera-side fault can reach the controller, for this host."""
    v = field_cfg.speed_mps * (1 - 2 * field_cfg.speed_variation)  # a lower bound on the speed: a later arrival
    if host.delay == "eq12":
        return max(actuation_delay_s(field_cfg.lookahead_mm, v * (1 + 4 * field_cfg.speed_variation),
                                     host.assumed_latency_s).wait_s - 0.5, 0.0)
    if host.delay == "ground" and host.row_lost_policy == "at_ground":
        return max((field_cfg.lookahead_mm - host.max_gap_mm) / 1000.0 / (v * (1 + 4 * field_cfg.speed_variation))
                   - 0.5, 0.0)
    return 0.0


def _score(loop, field_cfg, seed, arr, sent_s, sent_off, path, centre, events, faults, ctrl_cfg, host_end,
           ctrl_end) -> FieldRun:
    t, pos, vel, valve, sp = arr["t"], arr["pos"], arr["vel"], arr["valve"], arr["sp"]
    initial = path.offset_at_zero_shift_mm(0.0)
    final = float(arr["off"][-1])
    accuracy = alignment_accuracy(initial, final) if initial else math.nan
    # first correction: the first frame whose offset moves the setpoint by > threshold from the start position
    response, settled = math.nan, math.nan
    finite = np.isfinite(sp)
    change_idx = np.flatnonzero(finite & (np.abs(np.diff(np.concatenate(([centre], np.where(finite, sp, centre)))))
                                          >= CORRECTION_THRESHOLD_MM))
    for j, k in enumerate(change_idx):
        t_applied = t[k]
        prior = sent_s[sent_s <= t_applied + 1e-9]
        t_sent = float(prior[-1]) if prior.size else t_applied
        r = response_time_s(t, pos, vel, valve, sp, t_sent)
        if j == 0:
            response, settled = r, t_sent + r if math.isfinite(r) else math.nan
            break
    # Eq. 14: every correction action of the run, t_i = t_a − t_b, and T̄_i over them; unsettled ones counted
    # a proportional valve's command inside the spool's overlap passes no flow: neutral for Eq. 14 and openings
    overlap = 0.05 if ctrl_cfg.valve == "proportional" else 0.0
    opened = np.where(np.abs(valve) > overlap, valve, 0.0)
    actions = correction_actions(t, pos, vel, valve, sent_s, neutral_below=overlap)
    t_mean, n_done, n_open = mean_response_s(actions)
    spacing_m = field_cfg.plant_spacing_mm / 1000.0
    plant_x = np.arange(spacing_m, arr["x"][-1] + 1e-9, spacing_m)
    plant_off = np.interp(plant_x, arr["x"], arr["off"])
    # tracking is scored once the first correction is over: settled, or else first within the band of the row
    start_s = settled
    if not math.isfinite(start_s):
        near = np.flatnonzero(np.abs(arr["off"]) <= RESPONSE_BAND_MM)
        start_s = float(t[near[0]]) if near.size else 0.0
    after = plant_x >= np.interp(start_s, t, arr["x"])
    if field_cfg.score_seen_ground_only:
        after &= plant_x >= field_cfg.lookahead_mm / 1000.0
    rmse, p95 = tracking_stats(plant_off[after])
    band = within_band_pct(plant_off[after])
    duration_min = max(float(t[-1] - t[0]), 1e-9) / 60.0 if t.size else math.nan
    checks = tuple(check_fault(f, t, valve, arr["faults"], pos, sp, sent_s + LINK_LATENCY_S, events, ctrl_cfg,
                               camera_delay_s=_camera_delay_s(loop.host, field_cfg), spool=arr["spool"],
                               velocity_mm_s=vel) for f in faults)
    return FieldRun(
        loop=loop.name, speed_kmh=field_cfg.speed_kmh, seed=seed, time_s=t, x_m=arr["x"], offset_mm=arr["off"],
        position_mm=pos, velocity_mm_s=vel, setpoint_mm=sp, valve=valve, faults=arr["faults"], sent_s=sent_s,
        sent_offset_mm=sent_off, plant_x_m=plant_x, plant_offset_mm=plant_off, initial_offset_mm=initial,
        final_offset_mm=final, accuracy=accuracy, response_s=response,
        response_mean_s=t_mean, settled_s=settled, rmse_mm=rmse,
        p95_mm=p95, switches=switch_count(opened), events=events, fault_checks=checks,
        corrections=tuple(actions), corrections_done=n_done, corrections_unsettled=n_open, within_band_pct=band,
        openings_per_min=switch_count(opened) / duration_min, spool=arr["spool"],
        frames_sent=host_end.stats.sent, frames_dropped=host_end.stats.dropped,
        decoder_errors=ctrl_end.decoder.stats.errors,
    )


@dataclass(frozen=True)
class SpeedSummary:
    """Scores of several runs (seeds) at one speed with one loop; means with their run-to-run spread.

    Attributes:
        accuracy_mean, accuracy_min, accuracy_std: Eq. 13's Ā (the paper: the mean of 3 runs) and its spread.
        response_first_s: mean over runs of the FIRST correction's response (not the paper's definition).
        response_eq15_s: Eq. 15's T̄ = mean over runs of each run's Eq. 14 T̄_i (runs without a completed
            action are not in it, and are counted in ``runs_unsettled``).
        runs_unsettled: runs with no completed correction action; actions, actions_unsettled: all correction
            actions of all runs and those that never came to rest.
        rmse_mm, p95_mm, within_band_pct, openings_per_min: the user's scores (plants after the first correction).
    """

    loop: str
    speed_kmh: float
    runs: int
    accuracy_mean: float
    accuracy_min: float
    accuracy_std: float
    response_first_s: float
    response_eq15_s: float
    runs_unsettled: int
    actions: int
    actions_unsettled: int
    rmse_mm: float
    p95_mm: float
    within_band_pct: float
    openings_per_min: float
    switches_mean: float
    final_abs_mean_mm: float


def _nanmean(values) -> float:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan


def summarise(runs: Sequence[FieldRun]) -> SpeedSummary:
    """Means over runs; a run whose actions never settled is left out of the response mean AND counted in
    ``runs_unsettled`` (never dropped silently)."""
    acc = np.array([r.accuracy for r in runs])
    return SpeedSummary(
        loop=runs[0].loop, speed_kmh=runs[0].speed_kmh, runs=len(runs), accuracy_mean=float(np.nanmean(acc)),
        accuracy_min=float(np.nanmin(acc)), accuracy_std=float(np.nanstd(acc)),
        response_first_s=_nanmean([r.response_s for r in runs]),
        response_eq15_s=_nanmean([r.response_mean_s for r in runs]),
        runs_unsettled=sum(1 for r in runs if not math.isfinite(r.response_mean_s)),
        actions=sum(len(r.corrections) for r in runs),
        actions_unsettled=sum(r.corrections_unsettled for r in runs),
        rmse_mm=float(np.sqrt(_nanmean([r.rmse_mm**2 for r in runs]))),
        p95_mm=_nanmean([r.p95_mm for r in runs]),
        within_band_pct=_nanmean([r.within_band_pct for r in runs]),
        openings_per_min=_nanmean([r.openings_per_min for r in runs]),
        switches_mean=float(np.mean([r.switches for r in runs])),
        final_abs_mean_mm=float(np.mean([abs(r.final_offset_mm) for r in runs])),
    )


@dataclass(frozen=True)
class SweepResult:
    """All runs of a sweep and their per-(loop, speed) summaries."""

    runs: tuple[FieldRun, ...]
    summaries: tuple[SpeedSummary, ...] = field(default=())


def sweep(speeds_kmh: Sequence[float], loops: Sequence[LoopConfig], *, runs: int, base: FieldConfig,
          perception: PerceptionConfig | None = None, cylinder: CylinderConfig | None = None, seed: int = 0,
          faults: Sequence[Fault] = (), measured: MeasuredOffsets | None = None, progress: bool = False) -> SweepResult:
    """Run every loop at every speed ``runs`` times (seeds ``seed .. seed+runs−1``: same worlds for each loop).

    Every speed is checked against :func:`check_run_bounds` before the first run starts.
    """
    for v in speeds_kmh if measured is None else ():
        check_run_bounds(replace(base, speed_kmh=v), perception)
    jobs = [(loop, v, s) for loop in loops for v in speeds_kmh for s in range(seed, seed + runs)]
    it = jobs
    if progress:
        from tqdm import tqdm

        it = tqdm(jobs, desc="simulate", unit="run")
    out = [run_field(replace(base, speed_kmh=v), loop, perception=perception, cylinder=cylinder, seed=s,
                     faults=faults, measured=measured) for loop, v, s in it]
    summaries = []
    for loop in loops:
        for v in speeds_kmh:
            group = [r for r in out if r.loop == loop.name and r.speed_kmh == v]
            summaries.append(summarise(group))
    return SweepResult(runs=tuple(out), summaries=tuple(summaries))
