"""Sliding observer for the wheel (Sec. VI-B, eqs. 34-41), discrete at the ECU period.

Eq. (36) with the one measurement y = x2 and the estimation error e2 = x2_hat - x2:

    dx1_hat/dt = F1(x_hat) - h1 e2 - k1 sw(e2)
    dx2_hat/dt = F2(x_hat) - h2 e2 - k2 sw(e2)

F1, F2 the nominal model of eq. (27) at the estimate, h1, h2 linear gains [1/s], k1, k2
switching gains [rad/s^2], sw = sat(e2 / phi) with a boundary width phi [rad/s] (phi = 0:
sign, eq. 35). By default the x1 injection is matched, h1 = -(b1N/b2N) h2 and
k1 = -(b1N/b2N) k2, so that on the surface e2 = 0 (equivalent control, eq. 40) x1_hat
integrates the true deceleration whatever the mu-model error. With ``adapt=True`` (default)
a two-state Kalman correction of (x1_hat, road peak mu_p_hat) from the window-mean x2
injection is added; its windows follow the slip and its noise model follows the window
and the deceleration, so that sensor noise does not bias x1_hat. ``adapt=False`` is the
paper's constant-gain (36). The injection is integrated implicitly (backward Euler in e2).

Why the matched injection, why the constant-gain observer cannot be both robust and
convergent, the correction, its safeguards, the noise analysis with its measurements, the
limits and the discretisation: docs/MODEL.md, section 3.2.

Guards: below ``min_speed_radps`` (max of x1_hat and y) slip is undefined and the observer
only follows the wheel; estimates are clamped to [0, ``max_speed_radps``]; a frame with a
non-finite y or u is ignored. Pure, plain floats, no numpy on the step path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .model import NominalModel, slip, slip_partials
from .observer import Estimate


class SlidingObserverState(NamedTuple):
    """Estimate (x1, x2) [rad/s], road-peak estimate mu_p [-], covariance of (x1, mu_p)
    (P11 [(rad/s)^2], P12 [rad/s], P22 [-]), the open correction window: its length n
    [periods], the sum of the x2 injection v [rad/s^2] and of x2_hat [rad/s] over it, and
    lam_ref [-], the slip at the last correction (the window stays open while the wheel
    stays on that slip line)."""

    x1: float
    x2: float
    mu_p: float
    P11: float
    P12: float
    P22: float
    n: int
    sum_v: float
    sum_x2: float
    lam_ref: float = 0.0


@dataclass(frozen=True, slots=True)
class SlidingObserverParams:
    """Gains of eq. (36) and of the road-adaptive correction.

    Defaults were found for the shipped scenarios' car (b1N 32.7, b2N 1104 1/s^2, b3 1/(kg m^2),
    v0 25 m/s, lambda_p 0.17-0.25, model peak 0.7 on a 0.8 road), T = 1 ms.

    h2 [1/s], k2 [rad/s^2]: the x2 loop. k2 must exceed b2N |mu error| (about 1100 x 0.4 for
    a 10 % x1 error at the start of braking) to reach the surface; inside the boundary
    layer the loop is linear with bandwidth h2 + k2/phi = 475 1/s (the force measurement's
    bandwidth, vs. its noise).
    h1 [1/s], k1 [rad/s^2]: the x1 injection; None means matched, -(b1N/b2N) h2 and
    -(b1N/b2N) k2 (see docs/MODEL.md, section 3.2).
    phi: boundary-layer width of sat [rad/s]; 0 means sign.
    period_s: the ECU period T [s].
    adapt: the road-adaptive correction of (x1, mu_p) on (True) or the paper's plain (36).
    window: ECU periods per correction while the slip moves, the shortest window (3 ms:
    short against the ~50 ms brake application that carries most of the information).
    max_window: the longest window [periods], reached in steady slip (30 ms: the telescoped
    noise of a window mean is a tenth of a 3 ms window's; short against a change of road).
    speed_move: a window closes early once its mean wheel speed leaves the slip line of the
    last correction by more than this [rad/s] (0.005 in slip at 80 rad/s; about eight times
    the noise of the difference of two 3 ms means at 0.1 rad/s sensor noise, so noise alone
    does not close it, at any speed -- a threshold in slip, whose noise is sigma / x1, would
    be crossed by noise alone at low speed).
    sigma_x1_rel: initial std of x1_hat relative to the initial speed [-].
    sigma_mu_p: initial std of the road peak [-] (0.7 +- 0.15 spans wet to dry).
    q_x1, decel_error: the x1 random walk has the intensity q_x1 + (decel_error b1N mu)^2 x 1 s
    [(rad/s)^2/s]: the matched integration drifts by decel_error (errors in b1N/b2N, b3)
    times the deceleration it integrates, b1N mu at the estimate, taken as a random walk
    over one second; q_x1 the floor (drag, rounding). 4 %: q ~ 2 on dry asphalt (the old
    constant was 1), about twenty times less in std on ice, where the integration is that
    much better.
    q_mu_p: intensity of the road-peak random walk [1/s].
    r_mu: variance of the mean adhesion measured over ``window`` periods [-] (noise, lag,
    curve shape); an n-period window counts as n / window of them, R = r_mu window / n,
    so the information per second does not depend on how the windows are cut.
    gate: a residual beyond gate * sqrt(S) (S its predicted variance) means the road changed
    -- an icy patch -- since the vehicle speed cannot jump: mu_p's variance is reopened to
    sigma_mu_p^2 before the update, so the jump goes to mu_p, not to x1 (inf: off).
    max_slip_step: trust region of one correction, in slip [-]: far from the truth the
    curve's tangent overshoots (a 10 % start on a concave curve lands ~7 % on the other side).
    mu_p_min, mu_p_max: bounds of the road-peak estimate [-].
    correct_x1: the correction moves x1 and mu_p (True, the paper's scenarios) or mu_p only
    (False: x1 is carried by the matched integration and re-anchored on the wheel speed
    outside, ``ecu.reference_speed``; a car unlike the calibration then biases mu_p, which
    only scales the road estimate, instead of x1, which would move the slip).
    min_speed_radps, max_speed_radps: guards, see the module docstring [rad/s].
    """

    model: NominalModel
    h2: float = 100.0
    k2: float = 1500.0
    h1: float | None = None
    k1: float | None = None
    phi: float = 4.0
    period_s: float = 1e-3
    adapt: bool = True
    window: int = 3
    sigma_x1_rel: float = 0.1
    sigma_mu_p: float = 0.15
    q_x1: float = 1e-3
    q_mu_p: float = 1e-4
    r_mu: float = 0.04**2
    gate: float = 3.0
    max_slip_step: float = 0.02
    max_window: int = 30
    speed_move: float = 0.4
    decel_error: float = 0.04
    mu_p_min: float = 0.05
    mu_p_max: float = 1.5
    correct_x1: bool = True
    min_speed_radps: float = 1.0
    max_speed_radps: float = 1000.0

    def __post_init__(self) -> None:
        if not self.period_s > 0.0:
            raise ValueError("period_s must be positive")
        if not (self.h2 >= 0.0 and self.k2 >= 0.0 and self.phi >= 0.0):
            raise ValueError("need h2, k2, phi >= 0")
        if self.k2 == 0.0 and self.phi == 0.0 and self.h2 == 0.0:
            raise ValueError("the x2 loop needs a gain")
        if self.window < 1 or not self.r_mu > 0.0:
            raise ValueError("need window >= 1 and r_mu > 0")
        if self.max_window < self.window or not self.speed_move >= 0.0:
            raise ValueError("need max_window >= window and speed_move >= 0")
        if not (self.q_x1 >= 0.0 and self.decel_error >= 0.0):
            raise ValueError("need q_x1, decel_error >= 0")

    @property
    def matched_ratio(self) -> float:
        """-(b1N / b2N): the x1 injection per unit x2 injection that cancels the mu error."""
        return -self.model.b1N / self.model.b2N


class SlidingObserver:
    """The sliding observer of eq. (36) behind the ``ecu.observer.Observer`` interface."""

    def __init__(self, params: SlidingObserverParams) -> None:
        p = params
        self.params = p
        rho = p.matched_ratio
        self.h1 = rho * p.h2 if p.h1 is None else p.h1
        self.k1 = rho * p.k2 if p.k1 is None else p.k1
        T = p.period_s
        self._T = T
        self._den = 1.0 + T * p.h2  # implicit solve, outside the layer
        self._lim = p.phi * self._den + T * p.k2  # |a| below this: inside the layer
        self._inv_b2N = 1.0 / p.model.b2N
        self._inv_mu_pN = 1.0 / p.model.mu_p
        # A window's mean residual r = sum_v / (n b2N) beyond the gate, r^2 > gate^2 R(n) with
        # R(n) = r_mu window / n, reads sum_v^2 > n gate^2 b2N^2 r_mu window.
        self._sig = (p.gate * p.model.b2N) ** 2 * p.r_mu * p.window
        self._q1 = (p.decel_error * p.model.b1N) ** 2  # x 1 s, see q_x1

    def initial(self, y0: float, x1_0: float) -> SlidingObserverState:
        """x_hat(0) = (x1_0, y0), road peak = the model's, P = diag of the two sigmas."""
        p = self.params
        x1 = _clamp(x1_0, p.max_speed_radps)
        x2 = _clamp(y0, p.max_speed_radps)
        s1 = p.sigma_x1_rel * max(x1, x2, p.min_speed_radps)
        return SlidingObserverState(x1, x2, p.model.mu_p, s1 * s1, 0.0, p.sigma_mu_p**2, 0, 0.0, 0.0)

    def step(
        self, state: SlidingObserverState, y: float, u: float, x1_ref: float | None = None
    ) -> tuple[SlidingObserverState, Estimate]:
        """One ECU period: y the wheel speed measured at its end, u the torque held over it."""
        p = self.params
        if not (math.isfinite(y) and math.isfinite(u)):
            return state, Estimate(state.x1, state.x2)  # a bad frame: hold
        x1, x2, mu_p, P11, P12, P22, n, sum_v, sum_x2, lam_ref = state
        vmax = p.max_speed_radps
        if y < 0.0:
            y = 0.0
        if (x1 if x1 > y else y) < p.min_speed_radps:
            # Slip undefined (eq. 3): follow the wheel, hold x1, drop the open window.
            new = SlidingObserverState(x1, _clamp(y, vmax), mu_p, P11, P12, P22, 0, 0.0, 0.0)
            return new, Estimate(new.x1, new.x2)
        m = p.model
        T = self._T
        mu = m.mu(slip(x1, x2)) * (mu_p * self._inv_mu_pN)  # the curve scaled to the road peak
        F1 = m.b1N * mu - m.f1(x1)
        F2 = -m.b2N * mu + m.b3 * u
        # Implicit injection: e2 = a - T (h2 e2 + k2 sat(e2/phi)), a = error of the model alone.
        a = x2 + T * F2 - y
        lim = self._lim
        if -lim <= a <= lim:
            sw = a / lim if lim > 0.0 else 0.0
            e2 = p.phi * sw
        else:
            sw = 1.0 if a > 0.0 else -1.0
            e2 = (a - T * p.k2 * sw) / self._den
        x2 = _clamp(y + e2, vmax)
        x1 = x1 + T * (F1 - self.h1 * e2 - self.k1 * sw)
        if p.adapt:
            n += 1
            sum_v += p.h2 * e2 + p.k2 * sw  # v, the x2 injection [rad/s^2]
            sum_x2 += x2
            if n >= p.window:
                x2m = sum_x2 / n
                # While the wheel stays on the slip line of the last correction the periods are
                # one operating point: keep averaging (docs/MODEL.md, section 3.2). Close when it
                # leaves the line (new information), when the mean residual alone is beyond
                # the gate (the road changed), or at max_window.
                if (
                    n >= p.max_window
                    or not abs(x2m - (1.0 + lam_ref) * x1) <= p.speed_move
                    or sum_v * sum_v > n * self._sig
                ):
                    x1, mu_p, P11, P12, P22 = self._correct(x1, x2m, mu_p, P11, P12, P22, n, sum_v)
                    lam_ref = slip(x1, x2m)
                    n, sum_v, sum_x2 = 0, 0.0, 0.0
        x1 = _clamp(x1, vmax)
        return SlidingObserverState(x1, x2, mu_p, P11, P12, P22, n, sum_v, sum_x2, lam_ref), Estimate(x1, x2)

    def predict(self, state: SlidingObserverState, u: float) -> SlidingObserverState:
        """One period without a measurement (a dropped or rejected frame): the model alone
        carries the estimate, with the road peak as identified; the open window is dropped."""
        p = self.params
        x1, x2 = state.x1, state.x2
        if not math.isfinite(u) or (x1 if x1 > x2 else x2) < p.min_speed_radps:
            return state._replace(n=0, sum_v=0.0, sum_x2=0.0)
        m = p.model
        mu = m.mu(slip(x1, x2)) * (state.mu_p * self._inv_mu_pN)
        T = self._T
        x1 = _clamp(x1 + T * (m.b1N * mu - m.f1(x1)), p.max_speed_radps)
        x2 = _clamp(x2 + T * (-m.b2N * mu + m.b3 * u), p.max_speed_radps)
        q1 = p.q_x1 + self._q1 * mu * mu
        return state._replace(
            x1=x1, x2=x2, P11=state.P11 + q1 * T, P22=state.P22 + p.q_mu_p * T, n=0, sum_v=0.0, sum_x2=0.0
        )

    def _correct(
        self, x1: float, x2m: float, mu_p: float, P11: float, P12: float, P22: float, n: int, sum_v: float
    ) -> tuple[float, float, float, float, float]:
        """Kalman update of (x1, mu_p) from the window-mean adhesion residual mean(v)/b2N."""
        p = self.params
        m = p.model
        dt = n * self._T
        lam = slip(x1, x2m)
        H2 = m.mu(lam) * self._inv_mu_pN  # d(mu_hat)/d(mu_p)  [-]
        P11 += (p.q_x1 + self._q1 * (H2 * mu_p) ** 2) * dt  # q_x1 + (decel_error b1N mu_hat)^2
        P22 += p.q_mu_p * dt
        if x1 < p.min_speed_radps:
            return x1, mu_p, P11, P12, P22
        dl1, _ = slip_partials(x1, x2m)
        # d(mu_hat)/d(x1) [s/rad]; 0 when x1 is not corrected here (then P12 stays 0 and K1 = 0)
        H1 = mu_p * self._inv_mu_pN * m.dmu(lam) * dl1 if p.correct_x1 else 0.0
        r = sum_v * self._inv_b2N / n  # measured minus predicted adhesion
        PH1 = P11 * H1 + P12 * H2
        PH2 = P12 * H1 + P22 * H2
        R = p.r_mu * p.window / n  # n / window windows' worth of information
        S = H1 * PH1 + H2 * PH2 + R
        s2 = p.sigma_mu_p * p.sigma_mu_p
        if r * r > p.gate * p.gate * S and P22 < 0.25 * s2:
            # The adhesion jumped by more than the filter thinks x1 and mu_p can explain: the
            # road changed (the vehicle speed cannot jump). Reopen mu_p, forget the correlation.
            # Only once mu_p was known (P22 < s2/4): not again in the next windows.
            P22 = s2
            P12 = 0.0
            PH1 = P11 * H1
            PH2 = P22 * H2
            S = H1 * PH1 + H2 * PH2 + R
        K1, K2 = PH1 / S, PH2 / S
        # Trust region: one linearised step may move the slip estimate by at most
        # max_slip_step (far from the truth the curve's tangent overshoots); a cut step
        # shrinks P by the same fraction, so the next windows go on correcting.
        step = abs(dl1 * K1 * r)
        f = p.max_slip_step / step if step > p.max_slip_step else 1.0
        x1 += f * K1 * r
        mu_p += f * K2 * r
        P11 -= f * K1 * PH1
        P12 -= f * K1 * PH2
        P22 -= f * K2 * PH2
        # Keep P symmetric positive definite against rounding and the mu_p clamp.
        P11 = P11 if P11 > 1e-9 else 1e-9
        P22 = P22 if P22 > 1e-12 else 1e-12
        lim = math.sqrt(P11 * P22) * (1.0 - 1e-9)
        if not -lim <= P12 <= lim:  # also catches NaN
            P12 = lim if P12 > 0.0 else (-lim if P12 < 0.0 else 0.0)
        if mu_p < p.mu_p_min:
            mu_p = p.mu_p_min
        elif mu_p > p.mu_p_max:
            mu_p = p.mu_p_max
        return x1, mu_p, P11, P12, P22


def _clamp(x: float, hi: float) -> float:
    """Speeds are >= 0 and bounded; NaN maps to 0."""
    if x > 0.0:
        return x if x < hi else hi
    return 0.0
