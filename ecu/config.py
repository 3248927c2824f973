"""The ECU's sections of a scenario, read and checked into a ready ``EcuCore``."""

from __future__ import annotations

from dataclasses import dataclass

from scenarios.common import read_run, read_vehicle
from scenarios.reader import Document, Section

from .core import EcuCore, EcuParams, EcuState, SlipSchedule
from .observer import Observer, StateFeedback
from .sliding_controller import Bounds, SlidingController, SlidingControllerParams

FEEDBACKS = ("state", "ekf", "sliding")


@dataclass(frozen=True)
class EcuConfig:
    """What the ECU node needs: the core, the feedback's name, the nominal initial guess,
    and the shell's timeouts (in periods)."""

    core: EcuCore
    feedback: str
    period_s: float
    x1_0_guess_factor: float  # the observers' first x1 = factor * first measured wheel speed
    wheel_speed_timeout_periods: int
    recovery_periods: int  # good WheelSpeed frames in a row before leaving fallback

    def initial_state(self, y0: float) -> EcuState:
        """The ECU's state on its first wheel-speed measurement y0 [rad/s]."""
        return self.core.initial(y0, self.x1_0_guess_factor * y0)


def controller_params(doc: Document, c: Section | None = None) -> SlidingControllerParams:
    """[controller]'s scalar keys as the controller's parameters (App. A bounds from [vehicle])."""
    run = read_run(doc)
    veh = read_vehicle(doc)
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


def _observer(doc: Document, params: SlidingControllerParams) -> tuple[str, Observer, float]:
    """The feedback (default: the sliding observer, as an ABS measures wheel speed only)
    and the factor of the observers' first x1 guess over the first wheel speed."""
    o = doc.section("observer")
    kind = o.choice("feedback", FEEDBACKS, "sliding")
    guess = o.number("initial_speed_factor", 1.0, positive=True, max=2.0)
    if kind == "state":
        o.done()
        return kind, StateFeedback(), guess
    from . import observers_config  # the observers' own parameters

    return kind, observers_config.build(kind, o, params, read_vehicle(doc)), guess


def ecu_config(doc: Document) -> EcuConfig:
    """Everything the ECU reads: [run], [vehicle], [controller], [observer], [ecu]."""
    run = read_run(doc)
    veh = read_vehicle(doc)
    c = doc.section("controller")
    params = controller_params(doc, c)
    schedule = _schedule(c)
    c.done()
    kind, observer, guess = _observer(doc, params)
    e = doc.section("ecu")
    ecu_params = EcuParams(
        period_s=run.period_s,
        r_w=veh.r_w,
        target=schedule,
        activation_demand_nm=e.quantity("activation_demand", "N*m", 10.0, min=0.0),
        min_active_speed_mps=e.quantity("min_active_speed", "m/s", 1.0, min=0.0),
    )
    # 10 periods (10 ms at 1 ms): shorter than the E2E counter's 16-frame wrap, so a gap the
    # counter cannot see is always caught by the timeout.
    timeout = e.integer("wheel_speed_timeout_periods", 10, min=1, max=15)
    recovery = e.integer("recovery_periods", 5, min=1, max=1000)
    e.done()
    core = EcuCore(ecu_params, SlidingController(params), observer)
    return EcuConfig(core, kind, run.period_s, guess, timeout, recovery)

