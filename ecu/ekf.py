"""Extended Kalman filter for the wheel (Sec. VI-A, eqs. 31-33), discrete at the ECU period.

The continuous filter of eq. (32) is

    dx_hat/dt = f(x_hat) + g u + K (y - h(x_hat)),   K = P H^T R^-1,
    dP/dt     = F P + P F^T + Q - P H^T R^-1 H P,

with x = (x1, x2) = (w_v, w_w) [rad/s], f + g u the nominal model of eq. (27)
(``NominalModel.derivatives``), y = h(x) = x2, F = df/dx at x_hat (eq. 33,
``NominalModel.jacobian``) and H = [0 1]. Here it runs as a predict/update pair once per
ECU period T: the mean by RK4 on the nominal model, the covariance by
P <- Phi P Phi^T + Q T with Phi = expm(F T) in closed form (``expm2``), and the scalar
update in a closed form that keeps P symmetric positive definite. Q = diag(q11, q22)
[(rad/s)^2/s], R [(rad/s)^2], P0 [(rad/s)^2]: see ``EkfParams``.

The discretisation and why, the tuning, and what the filter cannot do (Fig. 7: a
steady vehicle-speed error when the road's mu peak differs from the model's):
docs/MODEL.md, section 3.1.

Pure: the step takes an ``EkfState`` and returns a new one; plain floats only (the step runs
once per 1 ms frame in pure Python).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .model import NominalModel
from .observer import Estimate


class EkfState(NamedTuple):
    """Posterior mean (x1, x2) [rad/s] and covariance P = [[P11, P12], [P12, P22]] [(rad/s)^2]."""

    x1: float
    x2: float
    P11: float
    P12: float
    P22: float


@dataclass(frozen=True, slots=True)
class EkfParams:
    """Tuning of the EKF. Defaults fit the shipped scenarios' car (b1N 32.7, b2N 1104 1/s^2, J_w 1 kg m^2)
    with a wheel-speed noise of about 0.1 rad/s.

    q11, q22: continuous process-noise intensities Q = diag(q11, q22) [(rad/s)^2/s].
    r: measurement-noise variance R [(rad/s)^2].
    p0_11, p0_22: initial covariance P0 = diag(p0_11, p0_22) [(rad/s)^2]; p0_11 says how
    wrong the initial vehicle-speed guess may be (8 rad/s ~ 10 % at 25 m/s).
    period_s: the ECU period T [s].
    min_speed_radps: below this max(x1, x2) slip is undefined (eq. 3): the model is switched
    off and the filter only tracks the wheel.
    max_speed_radps: estimates are clamped to [0, this]; no wheel turns faster.
    max_substeps: cap on the RK4 substeps of the mean prediction.
    p_max: cap on the variances, so that a long unobservable stretch cannot overflow.
    """

    model: NominalModel
    q11: float = 1.0
    q22: float = 100.0
    r: float = 0.01
    p0_11: float = 64.0
    p0_22: float = 0.01
    period_s: float = 1e-3
    min_speed_radps: float = 1.0
    max_speed_radps: float = 1000.0
    max_substeps: int = 16
    p_max: float = 1e6

    def __post_init__(self) -> None:
        if not self.period_s > 0.0:
            raise ValueError("period_s must be positive")
        if not (self.q11 >= 0.0 and self.q22 >= 0.0 and self.r > 0.0):
            raise ValueError("need q11, q22 >= 0 and r > 0")
        if not (self.p0_11 > 0.0 and self.p0_22 > 0.0):
            raise ValueError("P0 must be positive definite")


def expm2(a: float, b: float, c: float, d: float) -> tuple[float, float, float, float]:
    """expm([[a, b], [c, d]]) in closed form (Cayley-Hamilton): (E11, E12, E21, E22).

    With s = tr/2 and disc = s^2 - det, the eigenvalues are s +- sqrt(disc). Real distinct
    eigenvalues use the eigenvalue form (no cosh * exp overflow for stiff stable matrices),
    complex ones cos/sin, nearly equal ones a series in disc.
    """
    s = 0.5 * (a + d)
    disc = s * s - (a * d - b * c)
    if disc > 1e-8:
        q = math.sqrt(disc)
        l1, l2 = s + q, s - q
        e1, e2 = math.exp(min(l1, 700.0)), math.exp(min(l2, 700.0))
        beta = (e1 - e2) / (2.0 * q)
        alpha = (l1 * e2 - l2 * e1) / (2.0 * q)
        return alpha + beta * a, beta * b, beta * c, alpha + beta * d
    es = math.exp(min(s, 700.0))
    if disc < -1e-8:
        q = math.sqrt(-disc)
        ch, sh = math.cos(q), math.sin(q) / q
    else:  # cosh(q) ~ 1 + q^2/2, sinh(q)/q ~ 1 + q^2/6 with q^2 = disc
        ch, sh = 1.0 + 0.5 * disc, 1.0 + disc / 6.0
    return es * (ch + sh * (a - s)), es * sh * b, es * sh * c, es * (ch + sh * (d - s))


class ExtendedKalmanFilter:
    """The EKF of eqs. (31)-(33) behind the ``ecu.observer.Observer`` interface."""

    def __init__(self, params: EkfParams) -> None:
        self.params = params
        self._T = params.period_s

    def initial(self, y0: float, x1_0: float) -> EkfState:
        """x_hat(0) = (x1_0, y0), P(0) = P0."""
        p = self.params
        x1 = _clamp(x1_0, p.max_speed_radps)
        x2 = _clamp(y0, p.max_speed_radps)
        return EkfState(x1, x2, p.p0_11, 0.0, p.p0_22)

    def predict(self, state: EkfState, u: float) -> EkfState:
        """Carry mean and covariance over one period with the torque u [N m] held."""
        p = self.params
        m = p.model
        T = self._T
        x1, x2, P11, P12, P22 = state
        if max(x1, x2) < p.min_speed_radps:
            # Slip undefined (eq. 3): no model, Phi = I; the wheel is tracked by the update.
            return EkfState(x1, x2, min(P11 + p.q11 * T, p.p_max), P12, min(P22 + p.q22 * T, p.p_max))
        F11, F12, F21, F22 = m.jacobian(x1, x2)
        # Mean: RK4; substeps keep h |tr F| <= 0.5 (RK4 is stable to 2.78 on the real axis,
        # accurate to ~1e-4 of the fast transient at 0.5). One substep above ~20 rad/s.
        n = int(2.0 * abs(F11 + F22) * T) + 1
        if n > p.max_substeps:
            n = p.max_substeps
        h = T / n
        deriv = m.derivatives
        for _ in range(n):
            a1, a2 = deriv(x1, x2, u)
            b1, b2 = deriv(x1 + 0.5 * h * a1, x2 + 0.5 * h * a2, u)
            c1, c2 = deriv(x1 + 0.5 * h * b1, x2 + 0.5 * h * b2, u)
            d1, d2 = deriv(x1 + h * c1, x2 + h * c2, u)
            x1 += h * (a1 + 2.0 * (b1 + c1) + d1) / 6.0
            x2 += h * (a2 + 2.0 * (b2 + c2) + d2) / 6.0
        # Covariance: P <- Phi P Phi^T + Q T, Phi = expm(F T) at the prior mean.
        f11, f12, f21, f22 = expm2(F11 * T, F12 * T, F21 * T, F22 * T)
        m11 = f11 * P11 + f12 * P12
        m12 = f11 * P12 + f12 * P22
        m21 = f21 * P11 + f22 * P12
        m22 = f21 * P12 + f22 * P22
        P11 = m11 * f11 + m12 * f12 + p.q11 * T
        P12 = m11 * f21 + m12 * f22
        P22 = m21 * f21 + m22 * f22 + p.q22 * T
        return _guard(x1, x2, P11, P12, P22, p)

    def update(self, state: EkfState, y: float) -> EkfState:
        """Measurement update with y = x2 + v, v ~ N(0, R); H = [0 1]."""
        p = self.params
        x1, x2, P11, P12, P22 = state
        R = p.r
        S = P22 + R
        nu = y - x2  # innovation
        k1, k2 = P12 / S, P22 / S
        det = P11 * P22 - P12 * P12
        # Closed form of (I - K H) P; P11 from det P to avoid cancellation.
        return _guard(x1 + k1 * nu, x2 + k2 * nu, (det + P11 * R) / S, P12 * R / S, P22 * R / S, p)

    def step(self, state: EkfState, y: float, u: float, x1_ref: float | None = None) -> tuple[EkfState, Estimate]:
        """One ECU period: predict with the torque u applied over it, then update with y."""
        if not (math.isfinite(y) and math.isfinite(u)):
            return state, Estimate(state.x1, state.x2)  # a bad frame: hold
        new = self.update(self.predict(state, u), y)
        return new, Estimate(new.x1, new.x2)


def _clamp(x: float, hi: float) -> float:
    """Speeds are >= 0 and bounded; NaN maps to 0."""
    if x > 0.0:
        return x if x < hi else hi
    return 0.0


def _guard(x1: float, x2: float, P11: float, P12: float, P22: float, p: EkfParams) -> EkfState:
    """Clamp the mean to [0, max_speed] and keep P symmetric positive definite and bounded."""
    pmax = p.p_max
    P11 = min(max(P11, 1e-12), pmax) if P11 == P11 else pmax
    P22 = min(max(P22, 1e-12), pmax) if P22 == P22 else pmax
    lim = math.sqrt(P11 * P22) * (1.0 - 1e-9)
    if not -lim <= P12 <= lim:  # also catches NaN
        P12 = lim if P12 > 0.0 else (-lim if P12 < 0.0 else 0.0)
    return EkfState(_clamp(x1, p.max_speed_radps), _clamp(x2, p.max_speed_radps), P11, P12, P22)
