"""Wheel and vehicle dynamics, eqs. (1)-(8), and the fixed-step RK4 that integrates them.

States: x1 = w_v = v / r_w and x2 = w_w [rad/s] (eq. 6), plus the travelled distance
[m] that a road profile by distance needs. Input: brake torque T_b >= 0 [N m]; the
engine torque T_e is zero while braking, so T = -T_b.
"""

from __future__ import annotations

import math
from typing import Callable

from scenarios.common import VehicleData

from .tyre import AdhesionCurve

MIN_SPEED_RADPS = 1e-3  # slip's divisor is clamped here (slip is undefined at standstill)


def slip(x1: float, x2: float) -> float:
    """lambda = (w_w - w_v) / max(w_w, w_v), eq. (3); negative while braking."""
    d = x1 if x1 > x2 else x2
    return (x2 - x1) / (d if d > MIN_SPEED_RADPS else MIN_SPEED_RADPS)


Rhs = Callable[[float, float, float, float, float], tuple[float, float, float]]


def make_rhs(veh: VehicleData, curve: AdhesionCurve) -> Rhs:
    """The right-hand side f(x1, x2, mu_peak, brake_nm, b2n_scale) -> (dx1/dt, dx2/dt, dx/dt)
    of eqs. (1), (4), (5), with the vehicle's constants bound once (it runs 4 times per
    substep: attribute look-ups would cost more than the arithmetic).

    mu_peak is the road's peak adhesion, brake_nm the brake torque T_b >= 0, b2n_scale the
    factor of a parameter disturbance on b2N (Fig. 6). The brake is a friction device: it
    can hold a locked wheel (x2 = 0) but never turn it backwards, so x2's derivative is
    clipped at zero there.
    """
    N_v, N_w, r_w, M_v, C_v, J_w, F_w = veh.N_v, veh.N_w, veh.r_w, veh.M_v, veh.C_v, veh.J_w, veh.F_w_per_radps
    mu_of = curve.mu
    eps = MIN_SPEED_RADPS

    def rhs(x1: float, x2: float, mu_peak: float, brake: float, scale: float) -> tuple[float, float, float]:
        d = x1 if x1 > x2 else x2
        mu = mu_of((x2 - x1) / (d if d > eps else eps), mu_peak)  # eq. (3) into the curve
        f_t = mu * N_v  # eq. (4), tractive force of one wheel (negative while braking)
        v = r_w * x1
        dv = (N_w * f_t - C_v * v * (v if v > 0.0 else -v)) / M_v  # eq. (5)
        dx2 = (-brake - r_w * (f_t * scale + F_w * x2)) / J_w  # eq. (1)
        if x2 <= 0.0 and dx2 < 0.0:
            dx2 = 0.0
        if x1 <= 0.0 and dv < 0.0:
            dv = 0.0
        return dv / r_w, dx2, v

    return rhs


def rk4_step(f: Rhs, x1: float, x2: float, mu_peak: float, brake: float, scale: float, h: float) -> tuple[float, float, float]:
    """One classical RK4 step of length h with the inputs held: (x1, x2, distance gained)."""
    a1, a2, a3 = f(x1, x2, mu_peak, brake, scale)
    hh = 0.5 * h
    b1, b2, b3 = f(x1 + hh * a1, x2 + hh * a2, mu_peak, brake, scale)
    c1, c2, c3 = f(x1 + hh * b1, x2 + hh * b2, mu_peak, brake, scale)
    d1, d2, d3 = f(x1 + h * c1, x2 + h * c2, mu_peak, brake, scale)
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
