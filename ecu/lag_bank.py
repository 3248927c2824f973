"""The brake's lag, identified from the first application: a bank of reference speeds.

The reference speed (``ecu.reference_speed``) infers the tyre force from the wheel through
the torque as it believes the brake applies it (``torque_lag_s``, the calibrated lag and
dead time). A brake slower than calibrated makes that torque lead the real one (and a
faster one lag it): every application reads as a force the road did not give, the road
estimate jumps and x1_hat drifts before the first release can re-anchor it (issue 12's
envelope, seed 14: with the plant's lag given to the observer alone, 1,068 stops of 2,000
within 10 % of the limit against 854; given to it after the first anchor only, 871; both
with temporary changes to the code, docs/MODEL.md section 3.4). The ECU sees only its
request and the wheel, so it tells the lag from the wheel's response to its requests by
multiple-model identification, the bank of models of multiple-model adaptive estimation
(D. T. Magill, "Optimal adaptive estimation of sampled stochastic processes", IEEE Trans.
Autom. Control 10(4), 1965):

* one reference speed per candidate lag (the calibrated one first; ``lags_s``, built by
  ``ecu.observers_config``: up and down from it in steps, not below 0) runs from the start
  on the same measurements and requests;
* from the first request above ``release_torque_nm`` each sums the squares of its
  one-period prediction errors of the wheel speed (``ReferenceSpeed.prior_wheel_speed``),
  which a lag too short or too long makes large wherever the request moves;
* the estimate is the candidate's with the least sum so far, and after ``window_s`` of
  braking that candidate is kept and the others dropped (the bank then costs one
  reference speed per period).

Pure, plain floats.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from .observer import Estimate
from .reference_speed import ReferenceSpeed, ReferenceSpeedState


class LagBankState(NamedTuple):
    """``states`` the candidates' reference-speed states (only the kept one once chosen),
    ``sse`` their sums of squared prediction errors [(rad/s)^2], ``n`` the periods since
    the first request, ``chosen`` the kept candidate (-1: the window is open) and ``best``
    the one the estimate comes from (``chosen`` once kept); x1, x2, mu_p and kappa are
    that candidate's (the trace and the controller's road estimate read them)."""

    states: tuple[ReferenceSpeedState, ...]
    sse: tuple[float, ...]
    n: int
    chosen: int
    best: int

    @property
    def current(self) -> ReferenceSpeedState:
        """The state of the candidate the estimate comes from."""
        return self.states[0] if self.chosen >= 0 else self.states[self.best]

    @property
    def x1(self) -> float:
        return self.current.x1

    @property
    def x2(self) -> float:
        return self.current.x2

    @property
    def mu_p(self) -> float:
        return self.current.mu_p

    @property
    def kappa(self) -> float:
        return self.current.kappa


@dataclass(frozen=True, slots=True)
class LagBankParams:
    """window_s: how long after the first request the candidates run side by side [s];
    release_torque_nm: a request at or below this is no application [N m] (the
    reference speed's release threshold)."""

    window_s: float = 0.1
    release_torque_nm: float = 1.0


class LagBank:
    """Reference speeds that differ in the brake lag they believe, behind
    ``ecu.observer.Observer``; ``candidates[0]`` is the calibrated one."""

    def __init__(self, candidates: tuple[ReferenceSpeed, ...], params: LagBankParams) -> None:
        if not candidates:
            raise ValueError("a lag bank needs at least one candidate")
        self.candidates = candidates
        self.params = params
        self.lags_s = tuple(c.params.torque_lag_s for c in candidates)
        self._n_window = max(1, int(round(params.window_s / candidates[0].params.period_s)))

    def initial(self, y0: float, x1_0: float) -> LagBankState:
        states = tuple(c.initial(y0, x1_0) for c in self.candidates)
        return LagBankState(states, tuple(0.0 for _ in states), 0, -1, 0)

    def lag_s(self, state: LagBankState) -> float:
        """The lag the estimate runs on [s]."""
        return self.lags_s[state.best]

    def step(self, state: LagBankState, y: float, u: float,
             x1_ref: float | None = None) -> tuple[LagBankState, Estimate]:  # fmt: skip
        if state.chosen >= 0:
            s, est = self.candidates[state.chosen].step(state.states[0], y, u, x1_ref)
            return state._replace(states=(s,)), est
        applied = state.n > 0 or -u > self.params.release_torque_nm
        states: list[ReferenceSpeedState] = []
        sse: list[float] = []
        for i, obs in enumerate(self.candidates):
            old = state.states[i]
            e = y - obs.prior_wheel_speed(old, u) if applied and y == y else 0.0
            s, _ = obs.step(old, y, u, x1_ref)
            states.append(s)
            sse.append(state.sse[i] + e * e)
        n = state.n + 1 if applied else 0
        best = min(range(len(sse)), key=sse.__getitem__)  # the first of equals
        s = states[best]
        if n >= self._n_window:  # the window closes: the best candidate is kept
            return LagBankState((s,), (sse[best],), n, best, best), Estimate(s.x1, s.x2)
        return LagBankState(tuple(states), tuple(sse), n, -1, best), Estimate(s.x1, s.x2)

    def predict(self, state: LagBankState, u: float) -> LagBankState:
        """A period without a measurement: every open candidate predicts; nothing is summed."""
        if state.chosen >= 0:
            return state._replace(states=(self.candidates[state.chosen].predict(state.states[0], u),))
        return state._replace(states=tuple(c.predict(s, u) for c, s in zip(self.candidates, state.states)))
