"""The feedback interface: what the controller is told about the states.

An ``Observer`` is a pure step: it takes its state, the measured wheel speed y [rad/s]
and the torque u = T_e - T_b [N m] that was applied over the last period, and returns
its new state and an ``Estimate`` of x1 = w_v and x2 = w_w. Time advances by the ECU
period given at construction; there is no clock. The same code runs offline, in
lockstep over the bus and in real time.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, TypeVar

S = TypeVar("S")


class Estimate(NamedTuple):
    """What the controller runs on: x1 = w_v and x2 = w_w [rad/s]."""

    x1: float
    x2: float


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


class StateFeedback:
    """Full state feedback (Figs. 5 and 6): x1 from a reference speed sensor, x2 measured."""

    def initial(self, y0: float, x1_0: float) -> None:
        return None

    def step(self, state: None, y: float, u: float, x1_ref: float | None = None) -> tuple[None, Estimate]:
        if x1_ref is None:
            raise ValueError("state feedback needs a reference vehicle speed")
        return None, Estimate(x1_ref, y)
