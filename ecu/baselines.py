"""Baseline controllers to beat, behind the same interface as the SMC (``ecu.controller``).

* ``BangBang`` (``bangbang``): the full request while the slip is below 0.2, none above,
  the controller of MathWorks' ``sldemo_absbrake`` demo ("Modeling an Anti-Lock Braking
  System": desired relative slip 0.2, the bang-bang output smoothed by the hydraulic lag),
  here the plant's actuator ([actuator] tau, dead_time, rate_limit).
* ``RuleBased`` (``rule-based``): the phase logic of production ABS (pressure build, hold
  and dump) on the wheel's circumferential acceleration thresholds -a, +a, +A and a slip
  threshold, in the cycle described for Bosch's ABS in the Bosch Automotive Handbook
  ("Antilock braking system: control cycle") and in U. Kiencke and L. Nielsen, "Automotive
  Control Systems", Springer, 2nd ed. 2005, section 7.3 (see ``RuleBasedParams``).
* ``PassThrough`` (``off``): the driver's demand, as with no ABS (a locked-wheel stop).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from .model import MIN_SPEED_RADPS, slip
from .sliding_controller import ControllerOutput, SlidingControllerParams


class NoState:
    __slots__ = ()


_NO_STATE = NoState()


class PassThrough:
    """``off``: the request is the driver's demand."""

    def __init__(self, p: SlidingControllerParams) -> None:
        self.p = p

    def initial(self) -> NoState:
        return _NO_STATE

    def step(self, st: NoState, x1: float, x2: float, lambda_d: float, dlambda_d: float = 0.0,
             limit_nm: float | None = None, mu_road: float = float("nan")) -> tuple[NoState, ControllerOutput]:  # fmt: skip
        lim = self.p.T_max if limit_nm is None else max(0.0, limit_nm)
        lam = slip(x1, x2)
        return st, ControllerOutput(lim, lam - lambda_d, lam, 0.0, False, False)


class BangBang:
    """``bangbang``: all of the request below |slip| 0.2, nothing above (sldemo_absbrake)."""

    def __init__(self, p: SlidingControllerParams, threshold: float = 0.2) -> None:
        self.p = p
        self.threshold = threshold

    def initial(self) -> NoState:
        return _NO_STATE

    def step(self, st: NoState, x1: float, x2: float, lambda_d: float, dlambda_d: float = 0.0,
             limit_nm: float | None = None, mu_road: float = float("nan")) -> tuple[NoState, ControllerOutput]:  # fmt: skip
        lim = self.p.T_max if limit_nm is None or limit_nm > self.p.T_max else max(0.0, limit_nm)
        lam = slip(x1, x2)
        s = lam + self.threshold
        return st, ControllerOutput(lim if s > 0.0 else 0.0, s, lam, 0.0, False, True)


class Phase(IntEnum):
    BUILD = 1  # pressure build-up at the fast rate (the driver's pedal)
    HOLD_DECEL = 2  # -a crossed: hold, watch the slip
    DUMP = 3  # slip beyond the threshold (or -a with slip): pressure reduction
    HOLD_ACCEL = 4  # the wheel accelerates again: hold while above +a
    SLOW_BUILD = 5  # below +a (or after +A's build): build in small steps until -a again


@dataclass(frozen=True, slots=True)
class RuleBasedParams:
    """Thresholds on the wheel's circumferential acceleration r_w dw_w/dt [m/s^2] and on slip.

    The cycle and the role of each threshold follow the Bosch Automotive Handbook's ABS
    control cycle (and Kiencke and Nielsen 2005, section 7.3): -a marks the wheel's lock
    tendency (hold, then dump once the slip threshold is passed), +a the wheel's recovery
    (hold), +A a large re-acceleration (build fast, the road has more grip), and below +a
    the pressure is built again in small steps. Neither source gives numbers for a
    particular car; ours are calibrated for the bench's car: -a = -1.6 g (above the 1.2 g
    a wheel turning with a decelerating car reaches on dry asphalt, so normal braking
    never trips it), +a = +1 g, +A = +10 g, slip threshold 0.12 (below dry asphalt's peak
    slip, above ice's and snow's). Rates [N m/s]: fast build 20,000 (T_max in 0.125 s),
    slow build 3,000, dump 40,000; accel_filter_s is the time constant of the
    acceleration's first-order filter (a measured derivative is noisy)."""

    minus_a: float = -1.6 * 9.81
    plus_a: float = 1.0 * 9.81
    plus_A: float = 10.0 * 9.81
    slip_threshold: float = 0.12
    build_rate: float = 20000.0
    slow_build_rate: float = 3000.0
    dump_rate: float = 40000.0
    accel_filter_s: float = 0.005


class RuleBasedState:
    __slots__ = ("phase", "torque_nm", "x2_prev", "accel", "started")

    phase: int
    torque_nm: float
    x2_prev: float
    accel: float  # filtered wheel circumferential acceleration [m/s^2]
    started: bool

    def __init__(self, phase: int = 1, torque_nm: float = 0.0, x2_prev: float = 0.0, accel: float = 0.0,
                 started: bool = False) -> None:  # fmt: skip
        self.phase, self.torque_nm, self.x2_prev, self.accel, self.started = phase, torque_nm, x2_prev, accel, started


class RuleBased:
    """``rule-based``: build, hold and dump phases (see ``RuleBasedParams``)."""

    def __init__(self, p: SlidingControllerParams, r_w: float, rp: RuleBasedParams | None = None) -> None:
        self.p = p
        self.r_w = r_w
        self.rp = rp if rp is not None else RuleBasedParams()
        T = p.period_s
        self._alpha = T / (T + self.rp.accel_filter_s)

    def initial(self) -> RuleBasedState:
        return RuleBasedState()

    def step(self, st: RuleBasedState, x1: float, x2: float, lambda_d: float, dlambda_d: float = 0.0,
             limit_nm: float | None = None, mu_road: float = float("nan")) -> tuple[RuleBasedState, ControllerOutput]:  # fmt: skip
        p, rp = self.p, self.rp
        T = p.period_s
        lim = p.T_max if limit_nm is None or limit_nm > p.T_max else max(0.0, limit_nm)
        lam = slip(x1 if x1 > MIN_SPEED_RADPS else MIN_SPEED_RADPS, x2)
        if st.started:
            raw = self.r_w * (x2 - st.x2_prev) / T
            acc = st.accel + self._alpha * (raw - st.accel)
        else:
            acc = 0.0
        phase, torque = st.phase, st.torque_nm
        slipping = -lam > rp.slip_threshold
        if phase == Phase.BUILD:
            if acc < rp.minus_a:
                phase = Phase.HOLD_DECEL
        elif phase == Phase.HOLD_DECEL:
            if slipping:
                phase = Phase.DUMP
            elif acc > rp.minus_a:
                phase = Phase.SLOW_BUILD
        elif phase == Phase.DUMP:
            if acc > rp.minus_a and not slipping:
                phase = Phase.HOLD_ACCEL
        elif phase == Phase.HOLD_ACCEL:
            if acc > rp.plus_A:
                phase = Phase.BUILD
            elif acc < rp.plus_a:
                phase = Phase.SLOW_BUILD
        else:  # SLOW_BUILD
            if acc < rp.minus_a:
                phase = Phase.DUMP if slipping else Phase.HOLD_DECEL
        if phase == Phase.BUILD:
            torque += rp.build_rate * T
        elif phase == Phase.SLOW_BUILD:
            torque += rp.slow_build_rate * T
        elif phase == Phase.DUMP:
            torque -= rp.dump_rate * T
        saturated = torque < 0.0 or torque > lim
        torque = 0.0 if torque < 0.0 else (lim if torque > lim else torque)
        new = RuleBasedState(int(phase), torque, x2, acc, True)
        return new, ControllerOutput(torque, lam + rp.slip_threshold, lam, float(phase), False, saturated)
