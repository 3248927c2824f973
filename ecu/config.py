"""The ECU's sections of a scenario, read and checked into a ready ``EcuCore``.

The ECU reads [run], [controller], [observer] and [ecu], and the car only as it is
calibrated: [vehicle], [tyre], [road], [actuator] and [sensor] through
``scenarios.common.ecu_belief`` ([ecu.<table>] keys over the plant's). Nothing else of the
truth reaches it.
"""

from __future__ import annotations

from dataclasses import dataclass

from scenarios.common import (BELIEF_TABLES, ActuatorData, ecu_belief, read_actuator, read_road, read_run,
                              read_sensor, read_tyre, read_vehicle)  # fmt: skip
from scenarios.reader import Document, Section

from .core import EcuCore, EcuParams, EcuState, SlipSchedule
from .baselines import BangBang, PassThrough, RuleBased
from .controller import CONTROLLERS, Controller
from .observer import Observer, StateFeedback
from .robust_smc import RobustSmc, RobustSmcParams
from .sliding_controller import Bounds, SlidingController, SlidingControllerParams

FEEDBACKS = ("state", "ekf", "sliding")


@dataclass(frozen=True)
class EcuConfig:
    """What the ECU node needs: the core, the feedback's name, the nominal initial guess,
    and the shell's timeouts (in periods)."""

    core: EcuCore
    feedback: str
    period_s: float
    controller: str  # the controller's name, one of ecu.controller.CONTROLLERS
    x1_0_guess_factor: float  # the observers' first x1 = factor * first measured wheel speed
    wheel_speed_timeout_periods: int
    recovery_periods: int  # good WheelSpeed frames in a row before leaving fallback

    def initial_state(self, y0: float) -> EcuState:
        """The ECU's state on its first wheel-speed measurement y0 [rad/s]."""
        return self.core.initial(y0, self.x1_0_guess_factor * y0)


def controller_params(doc: Document, c: Section | None = None) -> SlidingControllerParams:
    """[controller]'s scalar keys as the controller's parameters (App. A bounds from the
    ECU's calibration of [vehicle])."""
    run = read_run(doc)
    veh = read_vehicle(ecu_belief(doc))
    c = c if c is not None else doc.section("controller")
    u = c.number("uncertainty", 0.28, min=0.0, max=0.9)  # App. A: every parameter within +-28 %
    p = SlidingControllerParams(
        b1N=Bounds.around(veh.b1N, u),
        b2N=Bounds.around(veh.b2N, u),
        b3=Bounds.around(veh.b3, u),
        C_v=Bounds.around(veh.C_v, u),
        r_w_over_M_v=veh.r_w / veh.M_v,
        mu_p_nominal=c.number("mu_p_nominal", positive=True, max=2.0),
        lambda_p=c.number("lambda_p", min=0.01, max=1.0),
        mu_p_min=c.number("mu_p_min", 0.5, positive=True, max=2.0),
        mu_p_max=c.number("mu_p_max", 0.9, positive=True, max=2.0),
        eta=c.quantity("eta", "1/s", positive=True),
        phi=c.number("phi", positive=True, max=1.0),
        zeta=c.number("zeta", 1.0, positive=True, max=10.0),
        T_max=c.quantity("T_max", "N*m", positive=True),
        period_s=run.period_s,
        max_gain_kT_over_phi=c.number("max_gain_kT_over_phi", 1.0, positive=True, max=2.0),
    )
    if not p.mu_p_min <= p.mu_p_nominal <= p.mu_p_max:
        raise c.error("mu_p_nominal", f"must lie within mu_p_min..mu_p_max ({p.mu_p_min:g}..{p.mu_p_max:g})")
    return p


def _schedule(c: Section) -> SlipSchedule:
    steps = []
    for t in c.subtables("target"):
        steps.append((t.quantity("from", "s", min=0.0), t.number("slip", min=-1.0, max=0.0)))
        t.done()
    if not steps:
        raise c.error("target", "missing: at least one [[controller.target]] with from and slip")
    if any(b[0] <= a[0] for a, b in zip(steps, steps[1:])):
        raise c.error("target", "steps must be in increasing time")
    return SlipSchedule(tuple(steps))


def _feedback(doc: Document, controller: str) -> tuple[str, bool]:
    """[observer] feedback (default: the sliding observer, as an ABS measures wheel speed
    only) and whether its vehicle speed is the anchored reference (``observers_config.reference``)."""
    from . import observers_config  # the observers' own parameters

    o = doc.section("observer")
    kind = o.choice("feedback", FEEDBACKS, "sliding")
    return kind, observers_config.reference(o, kind, controller) == "anchored"


def _observer(doc: Document, params: SlidingControllerParams, controller: str, act: ActuatorData) -> tuple[str, Observer, float]:
    """The feedback and the factor of the observers' first x1 guess over the first wheel speed."""
    from . import observers_config

    o = doc.section("observer")
    kind = o.choice("feedback", FEEDBACKS, "sliding")
    anchored = observers_config.reference(o, kind, controller) == "anchored"
    guess = o.number("initial_speed_factor", 1.0, positive=True, max=2.0)
    if kind == "state":
        o.done()
        return kind, StateFeedback(), guess

    return kind, observers_config.build(kind, o, params, read_vehicle(ecu_belief(doc)), anchored,
                                       act.tau_s + act.dead_time_s), guess  # fmt: skip


def _controller(kind: str, c: Section, params: SlidingControllerParams, act: ActuatorData, r_w: float,
                anchored: bool = False) -> Controller:  # fmt: skip
    """The controller of ``kind`` with its own [controller] keys (read for every kind, so
    that a file can switch kinds with one key); ``anchored``: the observer re-anchors on
    releases, so the SMC probes."""
    d = RobustSmcParams()
    smc = RobustSmcParams(
        q=c.quantity("q", "1/s", d.q, positive=True, max=1000.0),
        eps=c.quantity("eps", "1/s", d.eps, min=0.0, max=100.0),
        phi=params.phi,
        margin=c.number("target_margin", d.margin, positive=True, max=1.2),
        road_target=c.choice("slip_target", ("road", "schedule"), "road") == "road",
        delay_s=act.tau_s + act.dead_time_s,
        unknown_delay_s=c.quantity("unknown_delay", "s", d.unknown_delay_s, min=0.0, max=0.2),
        probe=anchored,
        probe_drop=c.number("probe_drop", d.probe_drop, positive=True, max=0.9),
        # Confirm the speed before the hand-over to the driver (1 m/s, [ecu] min_active_speed).
        confirm_speed_radps=c.quantity("confirm_speed", "m/s", 2.5, min=0.0, max=50.0) / r_w,
        hold_speed_radps=c.quantity("hold_speed", "m/s", 2.5, min=0.0, max=50.0) / r_w,
    )
    if kind == "smc":
        return RobustSmc(params, smc)
    if kind == "paper":
        return SlidingController(params)
    if kind == "bangbang":
        return BangBang(params)
    if kind == "rule-based":
        return RuleBased(params, r_w)
    return PassThrough(params)


def ecu_config(doc: Document) -> EcuConfig:
    """Everything the ECU reads: [run], [controller], [observer], [ecu], and the car as
    calibrated (``ecu_belief``)."""
    run = read_run(doc)
    belief = ecu_belief(doc)
    veh = read_vehicle(belief)
    tyre = read_tyre(belief)  # checked like the plant's tables; the ECU's own curve is [controller]'s
    read_road(belief, tyre)
    act = read_actuator(belief)
    read_sensor(belief)
    c = doc.section("controller")
    kind = c.choice("kind", CONTROLLERS, "smc")
    params = controller_params(doc, c)
    _, anchored = _feedback(doc, kind)
    controller = _controller(kind, c, params, act, veh.r_w, anchored)
    schedule = _schedule(c)
    c.done()
    feedback, observer, guess = _observer(doc, params, kind, act)
    e = doc.section("ecu")
    ecu_params = EcuParams(
        period_s=run.period_s,
        r_w=veh.r_w,
        target=schedule,
        activation_demand_nm=e.quantity("activation_demand", "N*m", 10.0, min=0.0),
        min_active_speed_mps=e.quantity("min_active_speed", "m/s", 1.0, min=0.0),
        # A locked wheel's dark tone wheel (no edges) is released, not a drop-out; not for
        # "off", which passes the driver's demand whatever the wheel does (EcuParams.dark_s).
        dark_s=0.0 if kind == "off" else e.quantity("dark_wheel_time", "s", 0.2, min=0.0, max=1.0),
        # The hand-over on the wheel's speed catches the SMC's floor holding a rolling car
        # under an estimate drifted high; the baselines keep their published mode logic.
        slow_s=0.5 if kind == "smc" else 0.0,
    )
    # 10 periods (10 ms at 1 ms): shorter than the E2E counter's 16-frame wrap, so a gap the
    # counter cannot see is always caught by the timeout.
    timeout = e.integer("wheel_speed_timeout_periods", 10, min=1, max=15)
    recovery = e.integer("recovery_periods", 5, min=1, max=1000)
    for name in BELIEF_TABLES:
        e.sub(name)  # the calibration tables, read above through ecu_belief
    e.done()
    core = EcuCore(ecu_params, controller, observer)
    return EcuConfig(core, feedback, run.period_s, kind, guess, timeout, recovery)

