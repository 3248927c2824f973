"""The controller interface: estimates in, a brake-torque request out, as a pure step.

Every controller the ECU can run (``CONTROLLERS``: the robust sliding mode ``smc``, the
paper's ``paper``, the baselines ``bangbang``, ``rule-based`` and ``off``) has the same
``initial() -> state`` and ``step(state, x1, x2, lambda_d, dlambda_d, limit_nm, mu_road)
-> (state, ControllerOutput)``: x1, x2 the estimates [rad/s], lambda_d the scheduled slip
target, limit_nm the driver's demand (an ABS only lowers what the driver asks for) and
mu_road the observer's road-peak estimate (NaN when it has none). They share the ECU's
calibrated model and limits (``p``: ``SlidingControllerParams``), which the supervisor's
plausibility checks read, so diagnostics and bus contract are the same for all.
"""

from __future__ import annotations

from typing import Protocol, TypeVar

from .sliding_controller import ControllerOutput, SlidingControllerParams

S = TypeVar("S")

CONTROLLERS = ("smc", "paper", "bangbang", "rule-based", "off")


class Controller(Protocol[S]):
    """One of ``CONTROLLERS`` (see the module doc)."""

    p: SlidingControllerParams

    def initial(self) -> S:
        """The state at the start of ABS control (and after each return to passive)."""
        ...

    def step(self, st: S, x1: float, x2: float, lambda_d: float, dlambda_d: float = 0.0,
             limit_nm: float | None = None, mu_road: float = float("nan")) -> tuple[S, ControllerOutput]:  # fmt: skip
        """One ECU period."""
        ...
