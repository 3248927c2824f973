"""The ECU's pure step: one period's measurements in, a brake request out.

Feedback (observer or reference speed) -> slip target -> sliding controller -> mode
logic. The modes are a production ABS's: PASSIVE (no braking demand: the driver's
demand passes), ABS_ACTIVE (the controller modulates below the driver's demand), and
FALLBACK (the measurements cannot be trusted: the ECU stops modulating and passes the
driver's demand, i.e. conventional braking). The I/O shell decides FALLBACK from
timeouts and rejected frames; this core takes it as an input.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any

from .controller import Controller
from .observer import Estimate, Observer, internals


class EcuMode(IntEnum):
    PASSIVE = 0
    ABS_ACTIVE = 1
    FALLBACK = 2


@dataclass(frozen=True, slots=True)
class SlipSchedule:
    """Desired slip lambda_d as steps: ``steps[i] = (from time [s], slip)``."""

    steps: tuple[tuple[float, float], ...]

    def at(self, t_s: float) -> float:
        lam = self.steps[0][1]
        for start, value in self.steps:
            if t_s >= start:
                lam = value
        return lam


@dataclass(frozen=True, slots=True)
class EcuParams:
    period_s: float
    r_w: float  # to turn the reference speed [m/s] into x1 [rad/s]
    target: SlipSchedule
    activation_demand_nm: float = 10.0  # the driver brakes: ABS may modulate
    # Below this speed a production ABS hands braking back to the driver (slip loses meaning
    # towards standstill, and the discrete loop meets the stiff low-speed slip dynamics).
    min_active_speed_mps: float = 1.0
    # A tone wheel shows no edges when the wheel stops: a sensor status DROPOUT while the car
    # moves and the wheel was already below lock_ratio of the car's speed is a locked wheel,
    # read as speed 0 for up to dark_s (EcuCore.reads_dark_as_locked). 0.2 s: a wheel
    # released from a lock on the paper's curve at lambda_p 0.06 on a 0.2 road (2 % of
    # adhesion at full slip) needs about 0.1 s to turn one tooth of a 48-tooth wheel.
    dark_s: float = 0.2
    lock_ratio: float = 0.8
    # A wheel read slower than min_active_speed for slow_s in a row (a stopped tone wheel
    # counts) while the speed estimate is below slow_est_mps is a car that slow, with an
    # estimate drifted high: the hand-over then comes on the wheel's speed, or the brake
    # stays at the controller's floor while the car rolls on (an envelope draw: 0.6 m/s
    # for 11 s, the estimate at 2.4 m/s). 0.5 s: a wheel released from a lock on the
    # paper's curve at lambda_p 0.06 on a 0.2 road passes 1 m/s within 0.15 s. 0: off
    # (the baselines: the floor that holds a rolling car is the SMC's).
    slow_s: float = 0.5
    slow_est_mps: float = 3.0


class EcuInput:
    """One period's measurements: wheel speed y [rad/s], whether the sensor vouches for it,
    the driver's brake demand [N m], the reference ground speed [m/s] (state feedback only),
    whether the shell has put the ECU in fallback, whether the sample passed the shell's
    plausibility check (if not, the observer predicts and control goes on), and the
    period's time t_k [s] from the frames' sequence (None: k * T)."""

    __slots__ = ("omega_w_radps", "sensor_ok", "brake_demand_nm", "v_ref_mps", "fallback", "plausible", "t_s")

    omega_w_radps: float
    sensor_ok: bool
    brake_demand_nm: float
    v_ref_mps: float | None
    fallback: bool
    plausible: bool
    t_s: float | None

    def __init__(
        self,
        omega_w_radps: float,
        sensor_ok: bool,
        brake_demand_nm: float,
        v_ref_mps: float | None = None,
        fallback: bool = False,
        plausible: bool = True,
        t_s: float | None = None,
    ) -> None:
        self.omega_w_radps = omega_w_radps
        self.sensor_ok = sensor_ok
        self.brake_demand_nm = brake_demand_nm
        self.v_ref_mps = v_ref_mps
        self.fallback = fallback
        self.plausible = plausible
        self.t_s = t_s


class EcuState:
    __slots__ = ("k", "controller", "observer", "applied_nm", "estimate", "dark", "slow")

    k: int  # periods handled; t = k * period
    controller: Any  # the controller's own state (ecu.controller)
    observer: Any
    applied_nm: float  # the request sent last period: the torque the observer assumes
    estimate: Estimate  # the last estimate, held while the sensor cannot be read
    dark: int  # periods in a row without tooth edges (sensor status DROPOUT)
    slow: int  # periods in a row with the wheel read below min_active_speed

    def __init__(
        self,
        k: int,
        controller: Any,
        observer: Any,
        applied_nm: float,
        estimate: Estimate,
        dark: int = 0,
        slow: int = 0,
    ) -> None:
        self.k = k
        self.controller = controller
        self.observer = observer
        self.applied_nm = applied_nm
        self.estimate = estimate
        self.dark = dark
        self.slow = slow


class EcuOutput:
    __slots__ = ("brake_torque_nm", "mode", "estimate", "slip_est", "slip_target", "s", "k_gain", "saturated")

    brake_torque_nm: float
    mode: EcuMode
    estimate: Estimate
    slip_est: float
    slip_target: float
    s: float
    k_gain: float
    saturated: bool

    def __init__(
        self,
        brake_torque_nm: float,
        mode: EcuMode,
        estimate: Estimate,
        slip_est: float,
        slip_target: float,
        s: float,
        k_gain: float,
        saturated: bool,
    ) -> None:
        self.brake_torque_nm = brake_torque_nm
        self.mode = mode
        self.estimate = estimate
        self.slip_est = slip_est
        self.slip_target = slip_target
        self.s = s
        self.k_gain = k_gain
        self.saturated = saturated


class EcuCore:
    """Observer + controller (any of ``ecu.controller.CONTROLLERS``) + modes; ``step`` is pure."""

    def __init__(self, params: EcuParams, controller: Controller, observer: Observer):
        self.p = params
        self.controller = controller
        self.observer = observer
        self._n_dark = int(round(params.dark_s / params.period_s))
        self._n_slow = max(1, int(round(params.slow_s / params.period_s))) if params.slow_s > 0.0 else 0
        self._slow_radps = params.min_active_speed_mps / params.r_w

    def reads_dark_as_locked(self, st: EcuState) -> bool:
        """Whether a sample without tooth edges (sensor status DROPOUT) this period reads as a
        locked wheel, speed 0, rather than a failed sensor: the wheel had fallen below
        lock_ratio of the car's estimated speed (or below min_active_speed, below), and it
        has been dark for less than dark_s (time enough for a released wheel to spin up; one
        that stays dark has a failed sensor). A tone wheel that stops gives no edges: in
        FALLBACK the driver's demand would hold it locked for the rest of the stop, since a
        wheel that does not turn never brings the edges back. Whatever the last request: a
        wheel that went dark just after the ECU's own release, taken for a drop-out, got the
        driver's full demand for a period and locked. Nor is a wheel last read (or a car
        estimated) below min_active_speed taken for a failed sensor when it goes dark: it
        is stopping, and a 48-tooth wheel below 1 m/s gives an edge every 40 ms or more (a
        lockstep envelope draw, the wheel read at 0.94 m/s and the car at 0.6 m/s, flagged
        a drop-out 50 ms before the car stopped)."""
        if st.dark:
            return st.dark < self._n_dark
        e = st.estimate
        slow = (e.x2 if e.x2 < e.x1 else e.x1) < self._slow_radps
        return self._n_dark > 0 and (slow or e.x2 < self.p.lock_ratio * e.x1)

    def initial(self, y0: float, x1_0: float, applied_nm: float = 0.0) -> EcuState:
        return EcuState(0, self.controller.initial(), self.observer.initial(y0, x1_0), applied_nm, Estimate(x1_0, y0))

    def step(self, st: EcuState, inp: EcuInput) -> tuple[EcuState, EcuOutput]:
        p = self.p
        t = st.k * p.period_s if inp.t_s is None else inp.t_s
        x1_ref = inp.v_ref_mps / p.r_w if inp.v_ref_mps is not None else None
        locked = not inp.sensor_ok and self.reads_dark_as_locked(st)
        if locked:
            # A stopped tone wheel: the controller sees the wheel at 0; the observer predicts
            # (a made-up 0 would open a release whose flat start and slow spin-up after the
            # lock its plateau test could take for the car's speed).
            obs = self.observer.predict(st.observer, -st.applied_nm)
            est = Estimate(obs.x1 if obs is not None else st.estimate.x1, 0.0)
        elif inp.sensor_ok and inp.plausible:
            obs, est = self.observer.step(st.observer, inp.omega_w_radps, -st.applied_nm, x1_ref)
        else:  # no wheel speed to trust: the model alone carries the estimate
            obs = self.observer.predict(st.observer, -st.applied_nm)
            est = Estimate(obs.x1, obs.x2) if obs is not None else st.estimate
        slow = st.slow
        if self._n_slow and (locked or (inp.sensor_ok and inp.plausible)):  # no reading: held
            slow = slow + 1 if locked or inp.omega_w_radps < self._slow_radps else 0
        lam_d = p.target.at(t)
        demand = inp.brake_demand_nm if inp.brake_demand_nm > 0.0 else 0.0
        mu_road = internals(obs)[3]  # the observer's road-peak estimate (NaN: none)
        ctrl, out = self.controller.step(st.controller, est.x1, est.x2, lam_d, 0.0, demand, mu_road)
        if inp.fallback or not (inp.sensor_ok or locked):
            mode, torque, ctrl = EcuMode.FALLBACK, demand, st.controller
        elif (demand < p.activation_demand_nm or est.x1 * p.r_w < p.min_active_speed_mps
              or (0 < self._n_slow <= slow and est.x1 * p.r_w < p.slow_est_mps)):  # fmt: skip
            mode, torque, ctrl = EcuMode.PASSIVE, demand, self.controller.initial()
        else:
            # A locked wheel is released fully: its friction can be below a controller's floor.
            mode, torque = EcuMode.ABS_ACTIVE, 0.0 if locked else out.brake_torque_nm
        dark = st.dark + 1 if not inp.sensor_ok and (locked or st.dark) else 0
        new = EcuState(st.k + 1, ctrl, obs, torque, est, dark, slow)
        # The target the controller used (the SMC may choose its own from the road estimate).
        return new, EcuOutput(torque, mode, est, out.slip, lam_d if out.target != out.target else out.target, out.s, out.k, out.saturated)

    def skip(self, st: EcuState, periods: int) -> EcuState:
        """Periods without a usable frame (lost on the bus): the observer predicts with the
        torque last sent, so the estimate does not stand still while the car slows."""
        obs = st.observer
        for _ in range(periods):
            obs = self.observer.predict(obs, -st.applied_nm)
        est = Estimate(obs.x1, obs.x2) if obs is not None else st.estimate
        return EcuState(st.k + periods, st.controller, obs, st.applied_nm, est, st.dark, st.slow)
