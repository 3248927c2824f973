"""Local observability of the wheel model from the wheel speed (Sec. V, App. B).

With y = h(x) = x2 (eq. 26) and the input held constant, the observability vector of
eq. (29) is

    O(x) = [y, dy/dt, d2y/dt2] = [x2, phi2, -b2N mu'(lambda) G],

where phi1 = dx1/dt = -f1(x1) + b1N mu(lambda), phi2 = dx2/dt = -b2N mu(lambda) + b3 u
(eq. 27 with f2 = 0), mu' = dmu/dlambda and G = dlambda/dt = lambda_1 phi1 + lambda_2 phi2
(lambda_i = dlambda/dx_i, eq. 9). The model is locally observable at x if the Jacobian
dO/dx (eq. 30; its terms in B2-B4) has rank 2. Its first row is [0, 1], so the rank drops
only if both (2,1) = -b2N mu' lambda_1 and (3,1) = -b2N (mu'' lambda_1 G + mu' dG/dx1)
vanish:

* at the peak of the mu curve (mu' = 0, lambda = +-lambda_p) when G = 0, i.e. with the one
  torque of (B7). That torque is the one that holds slip constant (eq. 11 with
  dlambda/dt = 0): exactly what a slip controller does once it sits at the peak, so this
  point is less rare than App. B suggests. mu'' != 0 there (B5-B6).
* (not in App. B) with the wheel locked, x2 = 0 while braking: lambda = -1 whatever x1, so
  lambda_1 = -x2/x1^2 = 0, and (3,1) = b2N mu'(-1) phi2 / x1^2 vanishes when phi2 = 0 --
  a locked wheel that stays locked says nothing about the vehicle speed.

This module is analysis, not the ECU step: it may use numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .model import MIN_SPEED_RADPS, NominalModel, slip, slip_partials

Matrix32 = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]


def d2mu(model: NominalModel, lam: float) -> float:
    """d2 mu / d lambda2 of the paper's curve, (B5): -2 a lambda (3 b - lambda^2) / (b + lambda^2)^3
    with a = 2 mu_p lambda_p, b = lambda_p^2; zero only at lambda = 0 and +-sqrt(3) lambda_p (B6)."""
    a = 2.0 * model.mu_p * model.lambda_p
    b = model.lambda_p * model.lambda_p
    den = b + lam * lam
    return -2.0 * a * lam * (3.0 * b - lam * lam) / (den * den * den)


def slip_second_partials(x1: float, x2: float) -> tuple[float, float, float]:
    """(lambda_11, lambda_12, lambda_22) of eq. (3) on the branch that applies."""
    if x1 >= x2:  # braking: lambda = x2/x1 - 1
        d = max(x1, MIN_SPEED_RADPS)
        return 2.0 * x2 / d**3, -1.0 / (d * d), 0.0
    d = max(x2, MIN_SPEED_RADPS)  # driving: lambda = 1 - x1/x2
    return 0.0, 1.0 / (d * d), -2.0 * x1 / d**3


def observability_vector(model: NominalModel, x1: float, x2: float, u: float) -> tuple[float, float, float]:
    """O = [y, dy/dt, d2y/dt2] of eq. (29) along the model, u held constant."""
    lam = slip(x1, x2)
    l1, l2 = slip_partials(x1, x2)
    phi1, phi2 = model.derivatives(x1, x2, u)
    G = l1 * phi1 + l2 * phi2
    return x2, phi2, -model.b2N * model.dmu(lam) * G


def observability_jacobian(model: NominalModel, x1: float, x2: float, u: float) -> Matrix32:
    """dO/dx of eq. (30), analytically (the terms of B2-B3). Rows: y, dy/dt, d2y/dt2."""
    lam = slip(x1, x2)
    l1, l2 = slip_partials(x1, x2)
    l11, l12, l22 = slip_second_partials(x1, x2)
    m1 = model.dmu(lam)
    m2 = d2mu(model, lam)
    phi1, phi2 = model.derivatives(x1, x2, u)
    F11, F12, F21, F22 = model.jacobian(x1, x2)  # d phi_i / d x_j, eq. (33)
    G = l1 * phi1 + l2 * phi2
    dG1 = l11 * phi1 + l1 * F11 + l12 * phi2 + l2 * F21
    dG2 = l12 * phi1 + l1 * F12 + l22 * phi2 + l2 * F22
    b2N = model.b2N
    return (
        (0.0, 1.0),
        (F21, F22),
        (-b2N * (m2 * l1 * G + m1 * dG1), -b2N * (m2 * l2 * G + m1 * dG2)),
    )


def observability_jacobian_numeric(
    model: NominalModel, x1: float, x2: float, u: float, rel_step: float = 1e-5
) -> Matrix32:
    """dO/dx by central differences, step rel_step * max(x1, x2). Keep away from lambda = 0,
    where slip has a kink (eq. 3) and the two sides of the difference see different branches."""
    h = rel_step * max(abs(x1), abs(x2), 1.0)
    p1 = observability_vector(model, x1 + h, x2, u)
    m1 = observability_vector(model, x1 - h, x2, u)
    p2 = observability_vector(model, x1, x2 + h, u)
    m2 = observability_vector(model, x1, x2 - h, u)
    rows = [((p1[i] - m1[i]) / (2.0 * h), (p2[i] - m2[i]) / (2.0 * h)) for i in range(3)]
    return rows[0], rows[1], rows[2]


def rate_scale(model: NominalModel, x1: float, x2: float) -> float:
    """A characteristic rate of the wheel mode [1/s]: |tr F| at zero slip,
    (b1N + b2N) dmu/dlambda(0) / max(x1, x2). Row k of dO/dx has units rad/s / s^k and is
    divided by this rate^k before the singular values are compared."""
    return (model.b1N + model.b2N) * model.dmu(0.0) / max(x1, x2, 1e-3)


def singular_values(J: Matrix32, scale: float = 1.0) -> tuple[float, float]:
    """(sigma_max, sigma_min) of diag(1, 1/scale, 1/scale^2) J."""
    A = np.array(J, dtype=float) / np.array([[1.0], [scale], [scale * scale]])
    s = np.linalg.svd(A, compute_uv=False)
    return float(s[0]), float(s[1])


def rank(J: Matrix32, scale: float = 1.0, rtol: float = 1e-6) -> int:
    """Numerical rank of the row-scaled dO/dx: singular values above rtol * sigma_max.
    rtol 1e-6 suits the central-difference Jacobian (error ~ step^2 + eps/step); the
    analytic one is good to ~1e-12."""
    smax, smin = singular_values(J, scale)
    if not smax > 0.0:
        return 0
    return 1 + (smin > rtol * smax)


def rank_at(model: NominalModel, x1: float, x2: float, u: float, rtol: float = 1e-6, numeric: bool = False) -> int:
    """Rank of dO/dx at one point (analytic Jacobian unless ``numeric``)."""
    jac = observability_jacobian_numeric if numeric else observability_jacobian
    return rank(jac(model, x1, x2, u), rate_scale(model, x1, x2), rtol)


def rank_drops(
    model: NominalModel,
    x1: Sequence[float] | np.ndarray,
    x2: Sequence[float] | np.ndarray,
    u: Sequence[float] | np.ndarray,
    rtol: float = 1e-6,
    numeric: bool = False,
) -> np.ndarray:
    """Indices along a run where dO/dx has rank < 2 (the model is not locally observable)."""
    x1a, x2a, ua = (np.asarray(v, dtype=float) for v in (x1, x2, u))
    if not x1a.shape == x2a.shape == ua.shape:
        raise ValueError("x1, x2 and u must have the same shape")
    bad = [i for i in range(x1a.size) if rank_at(model, x1a[i], x2a[i], ua[i], rtol, numeric) < 2]
    return np.array(bad, dtype=int)


def b7_torque(model: NominalModel, x1: float, lam: float | None = None) -> float:
    """The input u [N m] of (B7): at slip ``lam`` (default the braking peak -lambda_p) it makes
    G = dlambda/dt = 0, so that at the peak the (3,1) term of dO/dx vanishes and the rank drops.

    G = lambda_1 phi1 + lambda_2 phi2 = 0 gives phi2 = (x2/x1) phi1 on both branches, i.e.
    u = (b2N mu(lambda) + (x2/x1) (b1N mu(lambda) - f1(x1))) / b3.
    """
    if lam is None:
        lam = -model.lambda_p
    ratio = 1.0 + lam if lam <= 0.0 else 1.0 / (1.0 - lam)  # x2 / x1
    mu = model.mu(lam)
    return (model.b2N * mu + ratio * (model.b1N * mu - model.f1(x1))) / model.b3


def wheel_speed_at(x1: float, lam: float) -> float:
    """x2 for a given x1 and slip (eq. 3 inverted on its branch)."""
    if lam <= 0.0:
        return (1.0 + lam) * x1
    if lam >= 1.0:
        return math.inf
    return x1 / (1.0 - lam)
