"""The reference speed: the sliding observer's x1 re-anchored on the wheel speed.

The sliding observer's matched injection (``ecu.sliding_observer``) integrates the vehicle
deceleration it infers from the wheel through the calibrated model: a car lighter or
heavier than calibrated, or a wheel of another radius, scales that deceleration
(b1N / b2N = N_w J_w / (M_v r_w^2)), and x1_hat drifts by the error times the speed lost.
Nothing in steady slip shows it: the controller holds the wheel at (1 + lambda_d) x1_hat,
so the wheel follows the estimate. What does show it is the wheel rolling free: with the
brake released (applied torque at most ``release_torque_nm``) the tyre force goes to zero,
which happens at zero slip on every road, and the wheel spins up to the vehicle's speed
and stays there (its plateau). A production ABS builds its reference speed the same way,
from the wheel speed in the pressure-release phases of its cycle (Kiencke and Nielsen,
"Automotive Control Systems", 2005, section 7.3; Bosch Automotive Handbook, "Antilock
braking system"). This module adds, around the sliding observer:

* **anchor**: when, in a release, the filtered wheel speed reaches a plateau (it rose by
  less than ``rise_tol`` for at least ``flat_s`` and four times the time a spin-up at the
  road's rate b2N mu_p takes to rise by that much), x1_hat is set to the mean measured
  wheel speed over that plateau (the mean, not the maximum, so that sensor noise does not
  bias it), unless the plateau lies further below x1_hat than kappa_max could have drifted
  (a wheel still spinning up slowly), or it lies below half of x1_hat, or the wheel did
  not rise to it and it comes before ``late_s`` into the release (a brake slower than
  believed still holding the wheel, a locked one at 0, a tone wheel at a few rad/s whose
  edges come tens of ms apart);
* **learnt deceleration scale** kappa: x1_hat's decrease per period is kappa times the
  sliding observer's; at an anchor the drift of x1_hat as integrated since the last
  release that anchored (not x1_hat itself, which the lower bound pulls up with the wheel
  in the spin-up) over the decrease D since then corrects kappa by drift / D, weighted by
  D^2 / (D^2 + D_half^2), from the release's last plateau, so that a wrong mass or radius
  is learnt once and the next stretch does not drift (kappa within [kappa_min, kappa_max]);
* **lower bound**: while braking the wheel cannot be faster than the car, x1_hat >= the
  wheel speed filtered over ``bound_tau_s``;
* **road estimate held in releases**: near zero slip the force is near zero on every road,
  so the sliding observer's road peak is not corrected while the brake is off;
* **the wheel speed for the controller**: the sliding observer's x2_hat less its mean
  injection error over ``bias_tau_s`` (x2_hat sits off the wheel by the injection that the
  nominal curve's shape needs, a large part of the slip band that holds a curve peaking
  at a small slip).

When to release is the controller's choice (``ecu.robust_smc``'s probes); this observer
recognises any release by the torque alone. The sliding observer runs under it with
``correct_x1 = False`` (its road-adaptive correction moves only the road peak; x1 comes
from the scaled integration and the anchors), without its gate and with a faster road
random walk (``ecu.observers_config``; why: docs/MODEL.md, section 3.3). Pure, plain floats.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from .observer import Estimate
from .sliding_observer import SlidingObserver, SlidingObserverState


class ReferenceSpeedState(NamedTuple):
    """The estimate (x1, the reference speed, and x2, the wheel speed the controller runs
    on) [rad/s] and the road peak ``mu_p`` [-], from the sliding observer's state
    ``inner``; kappa [-]; D [rad/s] the unscaled decrease of x1 since the last release that
    anchored, x1_a [rad/s] x1 then (the start's estimate before the first), k0 the kappa
    used since then while the open release has anchored (0: it has not); the filtered
    wheel speed y_f [rad/s], and the open release: its length n_rel [periods], the highest
    y_f in it y_top and the lowest y_lo [rad/s], the periods since y_f last rose above
    y_top + rise_tol n_flat, the sum of y over those periods sum_flat, and whether this
    plateau has anchored x1; u_f [N m] the torque as the brake is believed to apply it (the
    request through the lag torque_lag_s); e2_f [rad/s] the sliding observer's mean
    injection error x2_hat - y (x2 = x2_hat - e2_f); y_b [rad/s] the wheel speed through
    bound_tau_s, x1's lower bound."""

    x1: float
    x2: float
    mu_p: float
    inner: SlidingObserverState
    kappa: float
    D: float
    y_f: float
    n_rel: int
    y_top: float
    n_flat: int
    sum_flat: float
    anchored: bool = False
    u_f: float = 0.0
    e2_f: float = 0.0
    k0: float = 0.0
    x1_a: float = 0.0
    y_lo: float = 0.0
    y_b: float = 0.0


@dataclass(frozen=True, slots=True)
class ReferenceSpeedParams:
    """period_s: the ECU period [s]; release_torque_nm: at or below this applied torque the
    brake counts as released [N m]; tau_f_s: the wheel-speed filter of the plateau test
    [s]; flat_s: how long the filtered wheel speed must stay within rise_tol of its top
    for a plateau [s], and two samples at least (at a 10 ms period one sample of a wheel
    still spinning up was taken for a plateau); rise_tol_radps + rise_tol_rel y: that
    tolerance [rad/s] (0.3 rad/s is above the 4 ms filter's noise at 0.5 rad/s of sensor
    noise); min_release_s: a shorter release anchors nothing [s]; kappa_min, kappa_max:
    bounds of the learnt scale (a car from 0.6 to 1.6 times the calibrated b2N / b1N);
    D_half_radps: the decrease at which an anchor's evidence about kappa counts half
    [rad/s]; torque_lag_s: the first-order lag through which the sliding observer is
    given the requested torque [s]: the brake's believed lag and dead time (a margin for
    an unknown lag made the nominal stops longer: 1.017 against 1.006 on dry);
    bias_tau_s: the mean of the injection error is taken over this [s]; late_s: a
    plateau the wheel did not rise to counts only this far into a release [s] (a brake
    slower than believed holds the wheel flat until it lets go: 25 ms of unknown lag and
    dead time in the envelope); bound_tau_s: the filter of the wheel speed that bounds
    x1 from below [s] (the plateau filter's 4 ms let sensor noise push x1_hat up by its
    peaks: about 4 % at 3 m/s with 0.4 rad/s in a sweep draw)."""

    period_s: float
    release_torque_nm: float = 1.0
    tau_f_s: float = 0.004
    flat_s: float = 0.006
    rise_tol_radps: float = 0.3
    rise_tol_rel: float = 0.003
    min_release_s: float = 0.004
    kappa_min: float = 0.6
    kappa_max: float = 1.6
    D_half_radps: float = 2.0
    torque_lag_s: float = 0.0
    bias_tau_s: float = 0.01
    late_s: float = 0.03
    bound_tau_s: float = 0.03


class ReferenceSpeed:
    """The sliding observer with the anchored reference speed, behind ``ecu.observer.Observer``."""

    def __init__(self, inner: SlidingObserver, params: ReferenceSpeedParams) -> None:
        self.inner = inner
        self.params = params
        T = params.period_s
        self._a = T / (T + params.tau_f_s)  # EMA weight of the plateau filter
        self._n_flat = max(2, int(round(params.flat_s / T)))
        self._n_min = max(1, int(round(params.min_release_s / T)))
        self._b2N = inner.params.model.b2N
        self._b = T / (T + params.torque_lag_s)
        self._g = T / (T + params.bias_tau_s)
        self._n_late = max(1, int(round(params.late_s / T)))
        self._c = T / (T + params.bound_tau_s)

    def initial(self, y0: float, x1_0: float) -> ReferenceSpeedState:
        s = self.inner.initial(y0, x1_0)
        return ReferenceSpeedState(s.x1, s.x2, s.mu_p, s, 1.0, 0.0, s.x2, 0, s.x2, 0, 0.0, x1_a=s.x1, y_b=s.x2)

    def step(
        self, state: ReferenceSpeedState, y: float, u: float, x1_ref: float | None = None
    ) -> tuple[ReferenceSpeedState, Estimate]:
        """One ECU period: y the measured wheel speed, u the torque held over the period."""
        u_f = state.u_f + self._b * (u - state.u_f) if u == u else state.u_f
        inner, est = self.inner.step(state.inner, y, u_f)
        if inner is state.inner:  # a bad frame: held
            return state, est
        p = self.params
        kappa, D = state.kappa, state.D
        dx1 = inner.x1 - state.inner.x1
        x1 = state.inner.x1 + kappa * dx1
        D -= dx1
        y_f = state.y_f + self._a * (y - state.y_f)
        n_rel, y_top, n_flat, sum_flat = state.n_rel, state.y_top, state.n_flat, state.sum_flat
        anchored = state.anchored
        k0, x1_a, y_lo = state.k0, state.x1_a, state.y_lo
        if -u <= p.release_torque_nm:
            # Near zero slip the force is near zero on every road: a release says nothing
            # about the road's peak, and with a noisy wheel speed it would drag it down.
            old = state.inner
            inner = inner._replace(mu_p=old.mu_p, P12=old.P12, P22=old.P22)
            tol = p.rise_tol_radps + p.rise_tol_rel * y_top
            if n_rel == 0:
                y_lo = y_f
            elif y_f < y_lo:
                y_lo = y_f
            if n_rel == 0 or y_f > y_top + tol:
                y_top, n_flat, sum_flat, anchored = y_f, 0, 0.0, False
            n_rel += 1
            n_flat += 1
            sum_flat += y
            anchor = sum_flat / n_flat
            # A plateau in a release: the wheel rolls free at the car's speed (once per
            # plateau; a later rise starts a new one). It must outlast a spin-up at the
            # road's rate, b2N mu_p, that would rise by less than tol: four times that
            # (22 ms on ice, the flat_s floor on dry). And a plateau far below x1_hat,
            # beyond what kappa_max could have drifted over D (and 3 % for offsets), is a
            # wheel still spinning up slowly, not the car's speed. Nor is one below half of
            # x1_hat, or one the wheel did not rise to from its lowest in the release before
            # late_s into it: a brake slower than believed holds the wheel flat at its slip (a
            # locked one at 0) until it lets go, and a wheel coming up from a lock under it
            # reads flat at a few rad/s on a tone wheel whose edges come tens of ms apart.
            n_need = plateau_periods(self._n_flat, tol, self._b2N * inner.mu_p * p.period_s, 4.0)
            if (not anchored and n_flat >= n_need and n_rel >= self._n_min
                    and x1 - anchor <= (p.kappa_max - 1.0) * D + 0.03 * x1
                    and anchor >= 0.5 * x1 and (anchor - y_lo > tol or n_rel >= self._n_late)):  # fmt: skip
                anchored = True
                # kappa is learnt from the release's last plateau against x1 as integrated
                # since the last release that anchored, without this release's anchors and
                # without the lower bound below (which in the spin-up pulls x1 to the wheel
                # and so hides the drift): a first plateau of a wheel still spinning up is
                # corrected by a later one and does not teach kappa its error.
                if k0 == 0.0:
                    k0 = kappa
                if D > 0.0:
                    w = D * D / (D * D + p.D_half_radps * p.D_half_radps)
                    kappa = k0 + w * (x1_a - k0 * D - anchor) / D
                    kappa = p.kappa_min if kappa < p.kappa_min else (p.kappa_max if kappa > p.kappa_max else kappa)
                x1 = anchor
                inner = inner._replace(P11=1e-4 * anchor * anchor, P12=0.0)  # 1 % after an anchor
        else:
            n_rel, n_flat, sum_flat, anchored = 0, 0, 0.0, False
            if k0 != 0.0:  # the end of a release that anchored: the next drift counts from here
                k0, x1_a, D = 0.0, x1, 0.0
        y_b = state.y_b + self._c * (y - state.y_b)
        if x1 < y_b:  # braking: the car is at least as fast as the wheel
            x1 = y_b
        inner = inner._replace(x1=x1)
        e2_f = state.e2_f + self._g * (inner.x2 - y - state.e2_f)
        x2 = inner.x2 - e2_f
        new = ReferenceSpeedState(x1, x2, inner.mu_p, inner, kappa, D, y_f, n_rel, y_top, n_flat, sum_flat,
                                  anchored, u_f, e2_f, k0, x1_a, y_lo, y_b)  # fmt: skip
        return new, Estimate(x1, x2)

    def prior_wheel_speed(self, state: ReferenceSpeedState, u: float) -> float:
        """The wheel speed [rad/s] the model predicts for the end of this period, before its
        measurement: the sliding observer's prediction with u through the believed lag, less
        the mean injection error (the wheel speed the controller runs on)."""
        u_f = state.u_f + self._b * (u - state.u_f) if u == u else state.u_f
        return self.inner.predict(state.inner, u_f).x2 - state.e2_f

    def predict(self, state: ReferenceSpeedState, u: float) -> ReferenceSpeedState:
        """A period without a measurement: the sliding observer's prediction, scaled by kappa;
        an open release is dropped (its plateau cannot be checked)."""
        u_f = state.u_f + self._b * (u - state.u_f) if u == u else state.u_f
        inner = self.inner.predict(state.inner, u_f)
        dx1 = inner.x1 - state.inner.x1
        inner = inner._replace(x1=state.inner.x1 + state.kappa * dx1)
        x1_a, D = (state.x1, 0.0) if state.k0 else (state.x1_a, state.D)  # a release that anchored ends
        return state._replace(x1=inner.x1, x2=inner.x2 - state.e2_f, mu_p=inner.mu_p, inner=inner, D=D - dx1,
                              n_rel=0, n_flat=0, sum_flat=0.0, anchored=False, u_f=u_f, k0=0.0, x1_a=x1_a)  # fmt: skip


def plateau_periods(n_floor: int, tol: float, spin_per_period: float, factor: float) -> int:
    """Periods a plateau must last: at least n_floor, and factor times the periods a
    spin-up of spin_per_period [rad/s per period] (b2N mu_p T, at the road estimate) takes
    to rise by tol [rad/s], so that a slow spin-up on ice is not taken for one."""
    if spin_per_period < 1e-9:
        spin_per_period = 1e-9
    n = int(factor * tol / spin_per_period) + 1
    return n if n > n_floor else n_floor
