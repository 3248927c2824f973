"""The plant as a pure step: state and brake request in, state out; and the sensor read.

``Plant.advance`` integrates one ECU period [t_k, t_k + T) with the brake request held
(zero-order hold, as the bus delivers it); ``Plant.measure`` is what the sensors report
at t_k. No I/O and no clock: the offline loop, the lockstep node and the real-time node
all drive this same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scenarios.common import VehicleData

from . import sensor as wss
from .actuator import BrakeActuator
from .dynamics import make_rhs, rk4_step, slip, substeps
from .road import RoadProfile
from .tyre import AdhesionCurve


@dataclass(frozen=True, slots=True)
class Driver:
    """The driver's brake demand [N m]: zero before ``start_s``, then ramping at
    ``ramp_nm_per_s`` (inf: a step) to ``demand_nm`` (a panic stop asks for T_max)."""

    demand_nm: float
    start_s: float = 0.0
    ramp_nm_per_s: float = math.inf

    def demand_at(self, t_s: float) -> float:
        if t_s < self.start_s:
            return 0.0
        if math.isinf(self.ramp_nm_per_s):
            return self.demand_nm
        return min(self.demand_nm, (t_s - self.start_s) * self.ramp_nm_per_s)


@dataclass(frozen=True, slots=True)
class ParameterChange:
    """b2N multiplied by ``scale`` on [start_s, end_s): the paper's Fig. 6 disturbance."""

    start_s: float
    end_s: float
    scale: float


@dataclass(frozen=True, slots=True)
class PlantConfig:
    vehicle: VehicleData
    curve: AdhesionCurve
    road: RoadProfile
    actuator: BrakeActuator
    sensor: wss.WheelSpeedSensor
    driver: Driver
    v0_mps: float
    slip0: float
    period_s: float
    b2n_changes: tuple[ParameterChange, ...] = ()
    ref_speed_noise_std_mps: float = 0.0  # the reference ground-speed sensor's noise
    min_substeps: int = 1
    max_substep_s: float = 1e-3  # at long ECU periods (10-20 ms) the plant still integrates at least every 1 ms
    h_kappa: float = 0.5  # substep bound h * |slip eigenvalue| (see dynamics.substeps)


class PlantState:
    """Everything the plant needs to go on: time, the two speeds, distance, the torque
    at the wheel, and the sensor's edge bookkeeping."""

    __slots__ = ("k", "x1", "x2", "distance_m", "brake_nm", "sensor", "request_nm", "pending")

    k: int  # ECU period index; t = k * period
    x1: float  # w_v [rad/s]
    x2: float  # w_w [rad/s]
    distance_m: float
    brake_nm: float  # applied brake torque at t_k
    sensor: wss.SensorState
    request_nm: float  # the request at the brake's input (after the dead time)
    pending: tuple[tuple[float, float], ...]  # requests in flight: (time they arrive [s], torque [N m])

    def __init__(
        self,
        k: int,
        x1: float,
        x2: float,
        distance_m: float,
        brake_nm: float,
        sensor: wss.SensorState,
        request_nm: float = 0.0,
        pending: tuple[tuple[float, float], ...] = (),
    ) -> None:
        self.k = k
        self.x1 = x1
        self.x2 = x2
        self.distance_m = distance_m
        self.brake_nm = brake_nm
        self.sensor = sensor
        self.request_nm = request_nm
        self.pending = pending


class PeriodResult:
    """What happened over one period: the mean torque applied, the road's peak, the
    substep count, and whether the request was clipped at 0 or T_max."""

    __slots__ = ("brake_mean_nm", "mu_peak", "b2n_scale", "substeps", "saturated")

    brake_mean_nm: float
    mu_peak: float
    b2n_scale: float
    substeps: int
    saturated: bool

    def __init__(self, brake_mean_nm: float, mu_peak: float, b2n_scale: float, substeps: int, saturated: bool) -> None:
        self.brake_mean_nm = brake_mean_nm
        self.mu_peak = mu_peak
        self.b2n_scale = b2n_scale
        self.substeps = substeps
        self.saturated = saturated


class Measurement:
    """What the plant's sensors report at t_k: the wheel-speed sensor and the reference
    ground-speed sensor (read by the ECU only with full state feedback)."""

    __slots__ = ("omega_w_radps", "status", "v_ref_mps", "brake_demand_nm")

    omega_w_radps: float
    status: wss.SensorStatus
    v_ref_mps: float
    brake_demand_nm: float

    def __init__(
        self,
        omega_w_radps: float,
        status: wss.SensorStatus,
        v_ref_mps: float,
        brake_demand_nm: float,
    ) -> None:
        self.omega_w_radps = omega_w_radps
        self.status = status
        self.v_ref_mps = v_ref_mps
        self.brake_demand_nm = brake_demand_nm


def noise_samples(seed: int, periods: int) -> np.ndarray:
    """Standard-normal samples for the sensors, one row (wheel, reference) per period.

    The random stream lives with the caller (the offline loop or the plant node), so the
    core stays pure and the same seed gives the same run offline and over the bus.
    """
    return np.random.default_rng(seed).standard_normal((periods + 1, 2))


class Plant:
    """A configured plant; its methods are pure functions of their arguments."""

    def __init__(self, cfg: PlantConfig):
        self.cfg = cfg
        self._rhs = make_rhs(cfg.vehicle, cfg.curve)
        # Per-period shortcuts: a uniform road, an ideal actuator, an ideal sensor.
        self._uniform_road = not cfg.road.segments
        self._ideal_actuator = cfg.actuator.ideal
        self._tone_wheel = cfg.sensor.teeth > 0

    def initial(self) -> PlantState:
        c = self.cfg
        x1 = c.v0_mps / c.vehicle.r_w
        x2 = (1.0 + c.slip0) * x1
        # Already braking at slip0 (Fig. 5): the torque that holds the wheel there.
        mu0 = c.curve.mu(c.slip0, c.road.peak_at(0.0, 0.0))
        brake0 = c.actuator.saturate(-c.vehicle.r_w * mu0 * c.vehicle.N_v)
        return PlantState(0, x1, x2, 0.0, brake0, wss.start_state(c.sensor, x2), brake0)

    def t(self, st: PlantState) -> float:
        return st.k * self.cfg.period_s

    def b2n_scale(self, t_s: float) -> float:
        scale = 1.0
        for ch in self.cfg.b2n_changes:
            if ch.start_s <= t_s < ch.end_s:
                scale = ch.scale
        return scale

    def measure(self, st: PlantState, noise_w: float = 0.0, noise_v: float = 0.0) -> tuple[PlantState, Measurement]:
        """The sensors at t_k; noise_* are standard-normal samples from the caller."""
        c = self.cfg
        t = self.t(st)
        sens, reading = wss.read(c.sensor, st.sensor, t, st.x2, noise_w)
        v_ref = max(0.0, c.vehicle.r_w * st.x1 + c.ref_speed_noise_std_mps * noise_v)
        if sens is not st.sensor:  # (an ideal sensor keeps no state; _replace costs more than a period's RK4 step)
            st = PlantState(st.k, st.x1, st.x2, st.distance_m, st.brake_nm, sens, st.request_nm, st.pending)
        return st, Measurement(reading.omega_radps, reading.status, v_ref, c.driver.demand_at(t))

    def advance(self, st: PlantState, request_nm: float) -> tuple[PlantState, PeriodResult]:
        """Integrate [t_k, t_k + T) with the brake request held."""
        c = self.cfg
        veh = c.vehicle
        T = c.period_s
        t0 = self.t(st)
        request = c.actuator.saturate(request_nm)
        saturated = request != request_nm
        mu_peak0 = c.road.peak_at(t0, st.distance_m)
        scale = self.b2n_scale(t0)
        min_n = c.min_substeps if T <= c.max_substep_s else max(c.min_substeps, math.ceil(T / c.max_substep_s - 1e-9))
        n = substeps(veh, c.curve.slope0(mu_peak0), st.x1, T, min_n, c.h_kappa)
        h = T / n
        dead = c.actuator.dead_time_s
        eff = request  # the request at the brake's input
        pending = st.pending
        if dead > 0.0:
            pending = pending + ((t0 + dead, request),)
            eff = st.request_nm
        x1, x2, dist, brake, sens = st.x1, st.x2, st.distance_m, st.brake_nm, st.sensor
        ideal, uniform, tone_wheel = self._ideal_actuator, self._uniform_road, self._tone_wheel
        step_only = c.actuator.tau_s == 0.0 and math.isinf(c.actuator.rate_nm_per_s)
        rhs = self._rhs
        torque_sum = 0.0
        mu_peak = mu_peak0
        b_next = b_mid = request
        for i in range(n):
            ts = t0 + i * h
            if not uniform:
                mu_peak = c.road.peak_at(ts, dist)
            if not ideal:
                while pending and pending[0][0] <= ts + 1e-12:
                    eff = pending[0][1]
                    pending = pending[1:]
                b_next = c.actuator.advance(brake, eff, h)
                # A lag or rate limit moves the torque through the substep (its midpoint); a
                # pure dead time steps it at the substep's start.
                b_mid = 0.5 * (brake + b_next) if step_only is False else b_next
            n1, n2, dd = rk4_step(rhs, x1, x2, mu_peak, b_mid, scale, h)
            if tone_wheel:
                sens = wss.track_edges(c.sensor, sens, ts, h, x2, n2)
            x1, x2, dist, brake = n1, n2, dist + dd, b_next
            torque_sum += b_mid
        new = PlantState(st.k + 1, x1, x2, dist, brake, sens, eff, pending)
        return new, PeriodResult(torque_sum / n, mu_peak0, scale, n, saturated)

    def slip(self, st: PlantState) -> float:
        return slip(st.x1, st.x2)

    def mu(self, st: PlantState) -> float:
        return self.cfg.curve.mu(slip(st.x1, st.x2), self.cfg.road.peak_at(self.t(st), st.distance_m))

    def speed_mps(self, st: PlantState) -> float:
        return self.cfg.vehicle.r_w * st.x1
