"""The feedback interface: what the controller is told about the states.

An ``Observer`` is a pure step: it takes its state, the measured wheel speed y [rad/s]
and the torque u = T_e - T_b [N m] that was applied over the last period, and returns
its new state and an ``Estimate`` of x1 = w_v and x2 = w_w. Time advances by the ECU
period given at construction; there is no clock. The same code runs offline, in
lockstep over the bus and in real time.
"""

from __future__ import annotations

from typing import Protocol, TypeVar

S = TypeVar("S")


class Estimate:
    """What the controller runs on: x1 = w_v and x2 = w_w [rad/s]."""

    __slots__ = ("x1", "x2")

    x1: float
    x2: float

    def __init__(self, x1: float, x2: float) -> None:
        self.x1 = x1
        self.x2 = x2


class Observer(Protocol[S]):
    """A state estimator behind one interface (state feedback, EKF, sliding observer)."""

    def initial(self, y0: float, x1_0: float) -> S:
        """The state before the first step: y0 the first measured wheel speed, x1_0 the
        initial guess of the vehicle angular speed."""
        ...

    def step(self, state: S, y: float, u: float, x1_ref: float | None = None) -> tuple[S, Estimate]:
        """Advance one ECU period. ``x1_ref`` is a reference-speed measurement; only the
        state-feedback 'observer' uses it."""
        ...

    def predict(self, state: S, u: float) -> S:
        """Advance one period without a measurement (sensor drop-out, a rejected frame)."""
        ...


def internals(state: object) -> tuple[float, float, float, float]:
    """(P11, P12, P22, mu_p) of an observer's state for the trace, NaN where it has none:
    the EKF's covariance of (x1, x2) (Fig. 7 f); the sliding observer's road-peak estimate."""
    nan = float("nan")
    if state is None:
        return nan, nan, nan, nan
    mu_p = getattr(state, "mu_p", None)
    if mu_p is not None:
        return nan, nan, nan, mu_p
    return getattr(state, "P11", nan), getattr(state, "P12", nan), getattr(state, "P22", nan), nan


class StateFeedback:
    """Full state feedback (Figs. 5 and 6): x1 from a reference speed sensor, x2 measured."""

    def initial(self, y0: float, x1_0: float) -> None:
        return None

    def step(self, state: None, y: float, u: float, x1_ref: float | None = None) -> tuple[None, Estimate]:
        if x1_ref is None:  # no reference this period (the ECU is in fallback then): no information
            return None, Estimate(y, y)
        return None, Estimate(x1_ref, y)

    def predict(self, state: None, u: float) -> None:
        return None
