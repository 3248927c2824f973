"""Wheel and vehicle dynamics, eqs. (1)-(8), and the fixed-step RK4 that integrates them.

States: x1 = w_v = v / r_w and x2 = w_w [rad/s] (eq. 6), plus the travelled distance
[m] that a road profile by distance needs. Input: brake torque T_b >= 0 [N m]; the
engine torque T_e is zero while braking, so T = -T_b.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from scenarios.common import VehicleData

from .tyre import AdhesionCurve

MIN_SPEED_RADPS = 1e-3  # slip's divisor is clamped here (slip is undefined at standstill)


def slip(x1: float, x2: float) -> float:
    """lambda = (w_w - w_v) / max(w_w, w_v), eq. (3); negative while braking."""
    d = x1 if x1 > x2 else x2
    return (x2 - x1) / (d if d > MIN_SPEED_RADPS else MIN_SPEED_RADPS)


class Environment(NamedTuple):
    """What is held over one substep besides the state: the road's peak adhesion, the
    brake torque at the wheel, and the b2N factor of a parameter disturbance (Fig. 6)."""

    mu_peak: float
    brake_nm: float
    b2n_scale: float = 1.0


def derivatives(veh: VehicleData, curve: AdhesionCurve, env: Environment, x1: float, x2: float) -> tuple[float, float, float]:
    """(dx1/dt, dx2/dt, dx/dt) from eqs. (1), (4), (5).

    The brake is a friction device: it can hold a locked wheel (x2 = 0) but never turn
    it backwards, so x2's derivative is clipped at zero there.
    """
    mu = curve.mu(slip(x1, x2), env.mu_peak)
    f_t = mu * veh.N_v  # eq. (4), tractive force of one wheel (negative while braking)
    v = veh.r_w * x1
    dv = (veh.N_w * f_t - veh.C_v * v * abs(v)) / veh.M_v  # eq. (5)
    dx2 = (-env.brake_nm - veh.r_w * (f_t * env.b2n_scale + veh.F_w_per_radps * x2)) / veh.J_w  # eq. (1)
    if x2 <= 0.0 and dx2 < 0.0:
        dx2 = 0.0
    if x1 <= 0.0 and dv < 0.0:
        dv = 0.0
    return dv / veh.r_w, dx2, v


def rk4_step(veh: VehicleData, curve: AdhesionCurve, env: Environment, x1: float, x2: float, h: float) -> tuple[float, float, float]:
    """One classical RK4 step of length h: (x1, x2, distance gained)."""
    a1, a2, a3 = derivatives(veh, curve, env, x1, x2)
    b1, b2, b3 = derivatives(veh, curve, env, x1 + 0.5 * h * a1, x2 + 0.5 * h * a2)
    c1, c2, c3 = derivatives(veh, curve, env, x1 + 0.5 * h * b1, x2 + 0.5 * h * b2)
    d1, d2, d3 = derivatives(veh, curve, env, x1 + h * c1, x2 + h * c2)
    k = h / 6.0
    n1 = x1 + k * (a1 + 2.0 * (b1 + c1) + d1)
    n2 = x2 + k * (a2 + 2.0 * (b2 + c2) + d2)
    return (n1 if n1 > 0.0 else 0.0), (n2 if n2 > 0.0 else 0.0), k * (a3 + 2.0 * (b3 + c3) + d3)


def substeps(veh: VehicleData, slope0: float, x1: float, period_s: float, min_steps: int, h_kappa: float) -> int:
    """How many RK4 substeps one ECU period needs.

    Linearised, the wheel's slip dynamics have the eigenvalue -(b2N + b1N) mu'(0) / x1:
    they stiffen as the car slows (at 0.5 m/s about -6000 1/s for a car). Each period is
    cut so that h * |eigenvalue| <= h_kappa, well inside RK4's stability limit (2.78) and
    accurate; the step stays fixed within the period.
    """
    kappa = (veh.b2N + veh.b1N) * slope0 / max(x1, MIN_SPEED_RADPS)
    n = math.ceil(period_s * kappa / h_kappa)
    return min(max(n, min_steps), 5000)
