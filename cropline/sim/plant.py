"""Plant models: what the valve command does to the implement.

Both are lumped, first-principles models meant to design and test a loop on a desk, not to replace a
rig test. Where a paper gives a figure it is used; where it is silent the default is a stated assumption.

:class:`RelayCylinderPlant` — the first paper's 3-position 4-way solenoid valve and double-acting cylinder
(HSGL01-50/dE) sliding the weeder platform, with a linear position sensor parallel to it:

- rod speed = flow / piston area: ``Q/A_bore`` extending, ``Q/(A_bore − A_rod)`` retracting (faster);
- the spool shifts a *switching delay* after the relay changes (DC solenoid valves of this class: 20–50 ms on,
  10–30 ms off), then the rod speed approaches its target with a first-order lag (oil compression, platform
  mass);
- hard stroke ends at 0 and ``stroke_mm``; the sensor adds Gaussian noise and quantises to an ADC step.

:class:`HitchPlant` — the second paper's electro-hydraulic proportional valve and push-pull cylinders swinging a
parallel four-bar hitch (link 500 mm, ±30°), with an absolute angle sensor:

- spool position follows the command with a first-order lag and has an overlap deadzone;
- hitch angular rate follows ``spool · max_rate`` through a second-order lag (oil column stiffness against the
  planter's inertia), which is what makes an aggressive PID overshoot;
- a centring load (soil on the openers) leaks the angle back toward 0 when the spool is centred, which is what
  makes a pure-P loop leave a steady-state error;
- the planter's lateral shift is ``l = l_AB·sin(φ)`` (the paper's Eq. 10 for a swing φ from the 90° initial angle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cropline.control.protocol import ValveState

LPM_TO_MM3_PER_S = 1e6 / 60.0


@dataclass(frozen=True)
class CylinderConfig:
    """Relay valve + double-acting cylinder (first paper). Units: mm, s, L/min.

    Attributes:
        bore_mm: piston diameter; HSGL01-50 → 50 mm.
        rod_mm: rod diameter; assumed 25 mm (the paper does not give it; 25–28 mm is usual for a 50 mm bore).
        stroke_mm: usable travel; the paper's achievable 0–150 mm.
        flow_lpm: oil flow to the cylinder; assumed 6 L/min (the tractor's remote circuit through a flow-control
            valve; gives 51 mm/s extending, 68 mm/s retracting, so a 40 mm correction takes about 0.8 s, the
            order of the paper's Table 3).
        switch_on_delay_s, switch_off_delay_s: relay + solenoid spool shift times; assumed 40 ms and 20 ms.
        flow_time_constant_s: first-order lag of rod speed after the spool shifts; assumed 30 ms.
        sensor_noise_mm: standard deviation of the position reading; assumed 0.1 mm.
        sensor_bits: ADC resolution over the stroke (STM32F407: 12 bits).
        start_mm: position at t = 0 (mid-stroke: implement centred on the tractor).
    """

    bore_mm: float = 50.0
    rod_mm: float = 25.0
    stroke_mm: float = 150.0
    flow_lpm: float = 6.0
    switch_on_delay_s: float = 0.04
    switch_off_delay_s: float = 0.02
    flow_time_constant_s: float = 0.03
    sensor_noise_mm: float = 0.1
    sensor_bits: int = 12
    start_mm: float = 75.0

    @property
    def extend_speed_mm_s(self) -> float:
        return self.flow_lpm * LPM_TO_MM3_PER_S / (math.pi / 4 * self.bore_mm**2)

    @property
    def retract_speed_mm_s(self) -> float:
        return self.flow_lpm * LPM_TO_MM3_PER_S / (math.pi / 4 * (self.bore_mm**2 - self.rod_mm**2))

    @property
    def centre_mm(self) -> float:
        return self.stroke_mm / 2


class RelayCylinderPlant:
    """State: spool (after the switching delay), rod velocity (mm/s), position (mm). Advance with :meth:`step`."""

    def __init__(self, config: CylinderConfig | None = None, *, speed_scale: float = 1.0) -> None:
        self.config = config or CylinderConfig()
        c = self.config
        self.speed_scale = speed_scale  # run-to-run scatter of flow (oil temperature, engine speed)
        self.position_mm = c.start_mm
        self.velocity_mm_s = 0.0
        self._spool = 0  # plain ints inside the 1 kHz loop; see the spool property
        self._commanded = 0
        self._pending_at = math.inf
        self._pending_state = 0
        self.time_s = 0.0
        self._v_extend = c.extend_speed_mm_s * speed_scale
        self._v_retract = -c.retract_speed_mm_s * speed_scale
        self._lsb = c.stroke_mm / (2**c.sensor_bits - 1)

    @property
    def spool(self) -> ValveState:
        """Where the spool is now (after the switching delay)."""
        return ValveState(self._spool)

    def step(self, command: ValveState | int, dt_s: float) -> None:
        """Advance ``dt_s`` with the relay commanding ``command`` (−1 retract, 0 neutral, +1 extend)."""
        c = self.config
        command = int(command)
        if command != self._commanded:
            if command not in (-1, 0, 1):
                raise ValueError(f"relay command must be -1, 0 or 1, got {command}")
            self._commanded = command
            if command == self._spool:
                self._pending_at = math.inf
            else:
                delay = c.switch_off_delay_s if command == 0 else c.switch_on_delay_s
                self._pending_at, self._pending_state = self.time_s + delay, command
        self.time_s += dt_s
        if self.time_s >= self._pending_at - 1e-12:
            self._spool, self._pending_at = self._pending_state, math.inf
        target = self._v_extend if self._spool > 0 else self._v_retract if self._spool < 0 else 0.0
        alpha = 1.0 - math.exp(-dt_s / c.flow_time_constant_s) if c.flow_time_constant_s > 0 else 1.0
        self.velocity_mm_s += alpha * (target - self.velocity_mm_s)
        self.position_mm += self.velocity_mm_s * dt_s
        if self.position_mm <= 0.0:
            self.position_mm, self.velocity_mm_s = 0.0, max(self.velocity_mm_s, 0.0)
        elif self.position_mm >= c.stroke_mm:
            self.position_mm, self.velocity_mm_s = c.stroke_mm, min(self.velocity_mm_s, 0.0)

    def measure(self, rng: np.random.Generator) -> float:
        """The position sensor's reading, mm: noise, then ADC quantisation."""
        c = self.config
        raw = self.position_mm + (rng.normal(0.0, c.sensor_noise_mm) if c.sensor_noise_mm > 0 else 0.0)
        return min(max(round(raw / self._lsb) * self._lsb, 0.0), c.stroke_mm)


@dataclass(frozen=True)
class HitchConfig:
    """Proportional valve + four-bar swing hitch (second paper). Units: degrees, s, mm.

    Attributes:
        link_mm: four-bar link length l_AB (paper: 500 mm).
        angle_limit_deg: swing limit either side of the 90° initial angle (paper: 30°).
        max_rate_deg_s: swing rate at full spool; assumed 15 °/s (0.26 rad/s), just above the paper's fastest
            allowed 0.212 rad/s, so that its rate rule, not the valve, limits the speed.
        spool_time_constant_s: proportional valve spool lag; assumed 50 ms.
        spool_deadzone: fraction of spool travel that passes no flow (overlap); assumed 0.05.
        natural_freq_hz, damping: second-order lag from spool flow to hitch rate (oil column vs planter inertia);
            assumed 3 Hz, 0.5.
        centring_leak_per_s: with the spool centred the load leaks the angle back toward 0 at this fraction per
            second; assumed 0.01.
        sensor_resolution_deg: angle sensor step (PD-3806, 12-bit single turn: 360/4096).
        sensor_noise_deg: angle sensor noise; assumed 0.03° (well inside its 0.1° linear accuracy).
    """

    link_mm: float = 500.0
    angle_limit_deg: float = 30.0
    max_rate_deg_s: float = 15.0
    spool_time_constant_s: float = 0.05
    spool_deadzone: float = 0.05
    natural_freq_hz: float = 3.0
    damping: float = 0.5
    centring_leak_per_s: float = 0.01
    sensor_resolution_deg: float = 360.0 / 4096
    sensor_noise_deg: float = 0.03


class HitchPlant:
    """State: spool fraction, hitch angle (deg from the 90° initial), rate (°/s) and its derivative."""

    def __init__(self, config: HitchConfig | None = None, *, angle_deg: float = 0.0) -> None:
        self.config = config or HitchConfig()
        self.spool = 0.0
        self.angle_deg = angle_deg
        self.rate_deg_s = 0.0
        self._rate_dot = 0.0

    @property
    def lateral_mm(self) -> float:
        """Lateral shift of the planter, ``l_AB·sin(φ)`` (mm, positive = right)."""
        return self.config.link_mm * math.sin(math.radians(self.angle_deg))

    def step(self, spool_command: float, dt_s: float) -> None:
        """Advance ``dt_s`` with the valve commanded to ``spool_command`` ∈ [−1, 1]."""
        c = self.config
        cmd = max(-1.0, min(1.0, spool_command))
        alpha = 1.0 - math.exp(-dt_s / c.spool_time_constant_s) if c.spool_time_constant_s > 0 else 1.0
        self.spool += alpha * (cmd - self.spool)
        open_frac = max(abs(self.spool) - c.spool_deadzone, 0.0) / (1.0 - c.spool_deadzone)
        flow_rate = math.copysign(open_frac, self.spool) * c.max_rate_deg_s
        if open_frac == 0.0:
            flow_rate -= c.centring_leak_per_s * self.angle_deg
        wn = 2 * math.pi * c.natural_freq_hz
        # semi-implicit Euler of rate'' = wn²(flow_rate − rate) − 2ζ·wn·rate'
        self._rate_dot += dt_s * (wn * wn * (flow_rate - self.rate_deg_s) - 2 * c.damping * wn * self._rate_dot)
        self.rate_deg_s += dt_s * self._rate_dot
        self.angle_deg += dt_s * self.rate_deg_s
        lim = c.angle_limit_deg
        if abs(self.angle_deg) >= lim:
            self.angle_deg = math.copysign(lim, self.angle_deg)
            if self.rate_deg_s * self.angle_deg > 0:
                self.rate_deg_s, self._rate_dot = 0.0, 0.0

    def measure(self, rng: np.random.Generator) -> float:
        """The angle sensor's reading, degrees."""
        c = self.config
        raw = self.angle_deg + (rng.normal(0.0, c.sensor_noise_deg) if c.sensor_noise_deg > 0 else 0.0)
        return round(raw / c.sensor_resolution_deg) * c.sensor_resolution_deg


# ------------------------------------------------------------------------------------------ force-based side-shift

CENTRE_TYPES = ("closed", "tandem", "float")
G_MPS2 = 9.81


@dataclass(frozen=True)
class SideShiftConfig:
    """The first paper's side-shift frame with its hydraulics as forces, for what the speed-source model ignores.

    Units: mm, N, kg, s, L/min, MPa. Every default the paper does not give is marked *chosen* (see
    ``docs/control_assumptions.md``).

    Attributes:
        bore_mm, rod_mm, stroke_mm, start_mm: HSGL01-50 (bore 50 mm; rod 25 mm chosen; stroke 150 mm).
        supply_flow_lpm: the tractor's remote-valve flow (chosen 6 L/min in the ``paper`` preset, fitted to Table 3;
            real remotes give 20–80 L/min).
        flow_control_lpm: a flow-control valve limiting the cylinder's flow (None: none — the paper's circuit has
            none: accumulator, 3/4 solenoid valve, check valve, relief valve).
        relief_mpa: relief-valve setting (chosen 16 MPa, a common tractor remote setting): the largest pressure.
        centre: the valve's centre (neutral) type — ``closed`` (all ports blocked: the rod is held by the oil,
            creeping only by spool leakage), ``tandem`` (A and B blocked, pump to tank: for the cylinder the same
            as closed; the supply is unloaded, so each opening first has to build pressure, modelled as
            ``tandem_build_s`` extra delay), ``float`` (A and B to tank: the rod is free and the soil's side load
            pushes the frame once it beats the static friction).
        valve: ``relay`` (3-position solenoid: spool −1/0/1 after ``switch_on_delay_s``/``switch_off_delay_s``) or
            ``proportional`` (spool follows the command with ``spool_time_constant_s`` and an overlap
            ``deadzone``).
        mass_kg: platform + weeder moved by the cylinder (chosen 350 kg).
        static_friction_n, kinetic_friction_n: Coulomb friction of the 4 oil-free bushings (chosen 600 / 400 N:
            μ ≈ 0.17 / 0.12 on 350 kg); static > kinetic is what makes stick-slip.
        viscous_n_per_mm_s: viscous friction (chosen 5 N per mm/s).
        soil_load_mean_n, soil_load_sigma_n, soil_load_length_m: the soil's side load on the tools (chosen 0 ± 300
            N, Gauss–Markov over 2 m of travel; fed by the simulator per step).
        bulk_modulus_mpa, line_volume_cm3: oil stiffness (1400 MPa) and the hose volume per side (chosen 200 cm³).
        leakage_lpm_per_mpa: spool leakage across a closed centre (chosen 0.01 L/min per MPa).
        sensor_noise_mm, sensor_bits: the position sensor (0.1 mm, 12 bits).
    """

    bore_mm: float = 50.0
    rod_mm: float = 25.0
    stroke_mm: float = 150.0
    start_mm: float = 75.0
    supply_flow_lpm: float = 6.0
    flow_control_lpm: float | None = None
    relief_mpa: float = 16.0
    centre: str = "closed"
    valve: str = "relay"
    switch_on_delay_s: float = 0.04
    switch_off_delay_s: float = 0.02
    tandem_build_s: float = 0.02
    spool_time_constant_s: float = 0.03
    deadzone: float = 0.05
    mass_kg: float = 350.0
    static_friction_n: float = 600.0
    kinetic_friction_n: float = 400.0
    viscous_n_per_mm_s: float = 5.0
    soil_load_mean_n: float = 0.0
    soil_load_sigma_n: float = 300.0
    soil_load_length_m: float = 2.0
    bulk_modulus_mpa: float = 1400.0
    line_volume_cm3: float = 200.0
    leakage_lpm_per_mpa: float = 0.01
    sensor_noise_mm: float = 0.1
    sensor_bits: int = 12

    def __post_init__(self) -> None:
        if self.centre not in CENTRE_TYPES:
            raise ValueError(f"SideShiftConfig.centre: {self.centre!r} is not one of {', '.join(CENTRE_TYPES)}")
        if self.valve not in ("relay", "proportional"):
            raise ValueError(f"SideShiftConfig.valve: {self.valve!r} is not relay or proportional")
        if self.static_friction_n < self.kinetic_friction_n:
            raise ValueError("SideShiftConfig: static friction must be >= kinetic friction")

    @property
    def centre_mm(self) -> float:
        return self.stroke_mm / 2

    @property
    def flow_lpm(self) -> float:
        """The flow the cylinder gets with the valve fully open (supply, or the flow-control valve's setting)."""
        return self.supply_flow_lpm if self.flow_control_lpm is None else min(self.supply_flow_lpm,
                                                                              self.flow_control_lpm)

    @property
    def area_extend_mm2(self) -> float:
        return math.pi / 4 * self.bore_mm**2

    @property
    def area_retract_mm2(self) -> float:
        return math.pi / 4 * (self.bore_mm**2 - self.rod_mm**2)

    @property
    def extend_speed_mm_s(self) -> float:
        return self.flow_lpm * LPM_TO_MM3_PER_S / self.area_extend_mm2

    @property
    def retract_speed_mm_s(self) -> float:
        return self.flow_lpm * LPM_TO_MM3_PER_S / self.area_retract_mm2


class SideShiftPlant:
    """Spool, hydraulic force (oil column as a spring), Coulomb + viscous friction, soil side load, stroke ends.

    State: ``position_mm``, ``velocity_mm_s``, ``force_n`` (net hydraulic force on the rod, + extends),
    ``spool`` (−1..1). ``side_load_n`` is set by the caller each step (the soil; + pushes toward extension).
    The oil column: ``dF/dt = K·(u − v) − F/τ_leak`` with ``u`` the flow's rod-speed equivalent and
    ``K = β·(A_ext² + A_ret²)/V``; ``|F|`` is capped by the relief valve; a float centre drops ``F`` to 0. A
    rod at rest stays at rest while ``|F + side load| ≤ static friction`` (stick); once it slips, kinetic
    friction opposes it until its speed crosses zero, when it sticks again.
    """

    def __init__(self, config: SideShiftConfig | None = None, *, speed_scale: float = 1.0) -> None:
        self.config = c = config or SideShiftConfig()
        self.speed_scale = speed_scale
        self.position_mm = c.start_mm
        self.velocity_mm_s = 0.0
        self.force_n = 0.0
        self.side_load_n = 0.0
        self.spool_position = 0.0
        self.time_s = 0.0
        self._commanded = 0.0
        self._pending_at = math.inf
        self._pending_state = 0.0
        volume = c.line_volume_cm3 * 1000.0 + c.area_extend_mm2 * c.stroke_mm / 2
        self._k = c.bulk_modulus_mpa * (c.area_extend_mm2**2 + c.area_retract_mm2**2) / volume  # N/mm
        # leakage as a force decay: ΔF = K·Δx_leak, Δx_leak = Q_leak/A, Q_leak = k_l·p, p = F/A
        leak_mm3_s_per_mpa = c.leakage_lpm_per_mpa * LPM_TO_MM3_PER_S
        self._leak_rate = self._k * leak_mm3_s_per_mpa / c.area_extend_mm2**2  # 1/s
        self._u_ext = c.extend_speed_mm_s * speed_scale
        self._u_ret = c.retract_speed_mm_s * speed_scale
        self._lsb = c.stroke_mm / (2**c.sensor_bits - 1)
        self._stuck = True

    @property
    def spool(self) -> ValveState:
        s = self.spool_position
        return ValveState(0 if abs(s) < 1e-9 else (1 if s > 0 else -1))

    def _advance_spool(self, command: float, dt_s: float) -> None:
        c = self.config
        if c.valve == "relay":
            state = float(int(round(max(min(command, 1.0), -1.0))))
            if state != self._commanded:
                self._commanded = state
                if state == self.spool_position:
                    self._pending_at = math.inf
                else:
                    delay = c.switch_off_delay_s if state == 0 else c.switch_on_delay_s
                    if c.centre == "tandem" and state != 0 and self.spool_position == 0:
                        delay += c.tandem_build_s
                    self._pending_at, self._pending_state = self.time_s + delay, state
            if self.time_s + dt_s >= self._pending_at - 1e-12:
                self.spool_position, self._pending_at = self._pending_state, math.inf
        else:
            target = max(min(float(command), 1.0), -1.0)
            a = 1.0 - math.exp(-dt_s / c.spool_time_constant_s) if c.spool_time_constant_s > 0 else 1.0
            self.spool_position += a * (target - self.spool_position)

    def step(self, command: float, dt_s: float) -> None:
        """Advance ``dt_s`` with the valve commanded to ``command`` (−1..1; a relay rounds it to −1/0/1)."""
        c = self.config
        self._advance_spool(command, dt_s)
        self.time_s += dt_s
        s = self.spool_position
        opening = max(abs(s) - (c.deadzone if c.valve == "proportional" else 0.0), 0.0) / (
            1.0 - (c.deadzone if c.valve == "proportional" else 0.0))
        u = math.copysign(opening, s) * (self._u_ext if s > 0 else self._u_ret) if opening > 0 else 0.0
        neutral = opening == 0
        if neutral and c.centre == "float":
            self.force_n = 0.0
        else:
            self.force_n += (self._k * (u - self.velocity_mm_s) - self.force_n * self._leak_rate) * dt_s
            cap = c.relief_mpa * (c.area_extend_mm2 if self.force_n > 0 else c.area_retract_mm2)
            self.force_n = max(min(self.force_n, cap), -cap)
        f = self.force_n + self.side_load_n
        v = self.velocity_mm_s
        if self._stuck:
            if abs(f) <= c.static_friction_n:
                v = 0.0
            else:
                self._stuck = False
                v += (f - math.copysign(c.kinetic_friction_n, f)) / c.mass_kg * 1000.0 * dt_s
        else:
            a = (f - math.copysign(c.kinetic_friction_n, v) - c.viscous_n_per_mm_s * v) / c.mass_kg * 1000.0
            v_new = v + a * dt_s
            if v != 0 and (v_new == 0 or math.copysign(1, v_new) != math.copysign(1, v)):
                v_new, self._stuck = 0.0, True
            v = v_new
        self.velocity_mm_s = v
        self.position_mm += v * dt_s
        if self.position_mm <= 0.0:
            self.position_mm, self.velocity_mm_s = 0.0, max(self.velocity_mm_s, 0.0)
        elif self.position_mm >= c.stroke_mm:
            self.position_mm, self.velocity_mm_s = c.stroke_mm, min(self.velocity_mm_s, 0.0)

    def measure(self, rng: np.random.Generator) -> float:
        c = self.config
        raw = self.position_mm + (rng.normal(0.0, c.sensor_noise_mm) if c.sensor_noise_mm > 0 else 0.0)
        return min(max(round(raw / self._lsb) * self._lsb, 0.0), c.stroke_mm)
