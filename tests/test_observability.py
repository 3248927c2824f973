"""App. B: the Jacobian of the observability vector, its rank, and the (B7) input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.model import NominalModel, slip_partials
from ecu.observability import (
    b7_torque,
    d2mu,
    observability_jacobian,
    observability_jacobian_numeric,
    observability_vector,
    rank_at,
    rank_drops,
    rate_scale,
    singular_values,
    slip_second_partials,
    wheel_speed_at,
)

from .truth_plant import Car

LAMBDA_PS = (0.17, 0.2, 0.25)


def model(lambda_p: float = 0.2, mu_p: float = 0.7) -> NominalModel:
    return Car().model(mu_p, lambda_p)


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
def test_d2mu_matches_finite_differences(lambda_p: float) -> None:
    m = model(lambda_p)
    for lam in np.linspace(-0.9, 0.9, 37):
        h = 1e-6
        fd = (m.dmu(lam + h) - m.dmu(lam - h)) / (2 * h)
        assert d2mu(m, lam) == pytest.approx(fd, rel=1e-6, abs=1e-6)
    # (B6): mu'' = 0 only at 0 and +-sqrt(3) lambda_p, and not at the peak.
    assert d2mu(m, math.sqrt(3.0) * lambda_p) == pytest.approx(0.0, abs=1e-9)
    assert abs(d2mu(m, -lambda_p)) > 1.0


@pytest.mark.parametrize("x1,x2", [(80.0, 70.0), (30.0, 5.0), (50.0, 60.0), (2.0, 2.5)])
def test_slip_second_partials_match_finite_differences(x1: float, x2: float) -> None:
    h = 1e-6 * max(x1, x2)
    l11, l12, l22 = slip_second_partials(x1, x2)
    a1, a2 = slip_partials(x1 + h, x2)
    b1, b2 = slip_partials(x1 - h, x2)
    c1, c2 = slip_partials(x1, x2 + h)
    d1, d2 = slip_partials(x1, x2 - h)
    scale = 1.0 / max(x1, x2) ** 2
    assert l11 == pytest.approx((a1 - b1) / (2 * h), abs=1e-6 * scale)
    assert l12 == pytest.approx((c1 - d1) / (2 * h), abs=1e-6 * scale)
    assert l12 == pytest.approx((a2 - b2) / (2 * h), abs=1e-6 * scale)
    assert l22 == pytest.approx((c2 - d2) / (2 * h), abs=1e-6 * scale)


def test_observability_vector_is_y_and_its_time_derivatives() -> None:
    """O = [y, dy/dt, d2y/dt2] along the model flow with u held (eq. 29)."""
    m = model()
    x1, x2, u = 80.0, 72.0, -700.0
    y, dy, d2y = observability_vector(m, x1, x2, u)
    assert y == x2
    assert dy == m.derivatives(x1, x2, u)[1]
    # d2y/dt2 = d/dt (dy/dt) along the flow: central difference over a short step.
    h = 1e-6
    f1, f2 = m.derivatives(x1, x2, u)
    ahead = observability_vector(m, x1 + h * f1, x2 + h * f2, u)[1]
    behind = observability_vector(m, x1 - h * f1, x2 - h * f2, u)[1]
    assert d2y == pytest.approx((ahead - behind) / (2 * h), rel=1e-5)


@settings(max_examples=300, deadline=None)
@given(
    lambda_p=st.sampled_from(LAMBDA_PS),
    x1=st.floats(5.0, 120.0),
    lam=st.one_of(st.floats(-0.95, -0.01), st.floats(0.01, 0.5)),
    u=st.floats(-3000.0, 500.0),
)
def test_analytic_jacobian_matches_central_differences(lambda_p: float, x1: float, lam: float, u: float) -> None:
    m = model(lambda_p)
    x2 = wheel_speed_at(x1, lam)
    Ja = np.array(observability_jacobian(m, x1, x2, u))
    Jn = np.array(observability_jacobian_numeric(m, x1, x2, u))
    # Per row (rows have different units): relative to the row, but never below a floor of
    # the row's natural size rate^k, so an analytic zero (the (2,1) term at the peak) is
    # compared with the differences' truncation error, not with zero.
    r = rate_scale(m, x1, x2)
    natural = np.array([[1.0], [r], [r * r]]) * 1e-3
    scale = np.maximum(np.abs(Ja).max(axis=1, keepdims=True), natural)
    assert np.all(np.abs(Ja - Jn) <= 1e-5 * scale + 1e-7)


@settings(max_examples=300, deadline=None)
@given(
    lambda_p=st.sampled_from(LAMBDA_PS),
    x1=st.floats(3.0, 120.0),
    lam=st.floats(-0.95, -0.005),
    u=st.floats(-3000.0, 0.0),
)
def test_rank_two_away_from_the_peak_with_the_b7_input(lambda_p: float, x1: float, lam: float, u: float) -> None:
    m = model(lambda_p)
    near_peak = abs(lam + lambda_p) < 1e-3 and abs(u - b7_torque(m, x1, lam)) < 10.0
    if not near_peak:
        x2 = wheel_speed_at(x1, lam)
        assert rank_at(m, x1, x2, u) == 2
        assert rank_at(m, x1, x2, u, numeric=True) == 2


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
@pytest.mark.parametrize("x1", [10.0, 50.0, 83.3])
def test_rank_drops_at_the_peak_with_the_b7_input(lambda_p: float, x1: float) -> None:
    m = model(lambda_p)
    lam = -lambda_p
    x2 = wheel_speed_at(x1, lam)
    u = b7_torque(m, x1)
    J = observability_jacobian(m, x1, x2, u)
    assert J[1][0] == pytest.approx(0.0, abs=1e-9)  # (2,1): mu' = 0 at the peak
    assert J[2][0] == pytest.approx(0.0, abs=1e-9)  # (3,1): the (B7) input makes it vanish
    assert rank_at(m, x1, x2, u) == 1
    assert rank_at(m, x1, x2, u, numeric=True) == 1
    # ...and only with that input, and only at the peak.
    for du in (-50.0, -1.0, 1.0, 50.0):
        assert rank_at(m, x1, x2, u + du) == 2
    for dl in (-0.01, 0.01):
        assert rank_at(m, x1, wheel_speed_at(x1, lam + dl), b7_torque(m, x1, lam + dl)) == 2


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
def test_b7_torque_holds_slip_constant(lambda_p: float) -> None:
    """(B7) is the torque with dlambda/dt = 0 -- what a slip controller settles on."""
    m = model(lambda_p)
    for x1 in (20.0, 83.3):
        for lam in (-0.05, -lambda_p, -0.4):
            x2 = wheel_speed_at(x1, lam)
            f1, f2 = m.derivatives(x1, x2, b7_torque(m, x1, lam))
            l1, l2 = slip_partials(x1, x2)
            assert l1 * f1 + l2 * f2 == pytest.approx(0.0, abs=1e-9)
    # a braking torque of the size the brief expects (~800 N m at the peak, mu_p 0.7)
    assert -1000.0 < b7_torque(m, 83.3) < -700.0


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
def test_rank_drops_along_a_run_only_at_the_peak(lambda_p: float) -> None:
    """A slip sweep through the peak with the slip-holding (B7) torque at every point: the
    rank drops exactly where the sweep sits on the peak; with any other torque, nowhere."""
    m = model(lambda_p)
    lams = np.sort(np.concatenate([np.linspace(-0.0205, -0.5, 40), [-lambda_p]]))  # grid misses the peak by >= 1e-3
    x1 = np.linspace(83.0, 40.0, lams.size)
    x2 = np.array([wheel_speed_at(a, b) for a, b in zip(x1, lams)])
    u = np.array([b7_torque(m, a, b) for a, b in zip(x1, lams)])
    peak = int(np.flatnonzero(lams == -lambda_p)[0])
    assert rank_drops(m, x1, x2, u).tolist() == [peak]
    assert rank_drops(m, x1, x2, u, numeric=True).tolist() == [peak]
    assert rank_drops(m, x1, x2, u - 100.0).size == 0


def test_locked_wheel_with_balancing_torque_is_unobservable() -> None:
    """Beyond App. B: x2 = 0 gives lambda = -1 for every x1, so (2,1) = 0; with the torque
    that keeps the locked wheel locked, (3,1) = 0 too. A locked wheel says nothing of v."""
    m = model()
    x1 = 40.0
    u_hold = m.b2N * m.mu(-1.0) / m.b3
    assert rank_at(m, x1, 0.0, u_hold) == 1
    assert rank_at(m, x1, 0.0, u_hold - 100.0) == 2


def test_singular_values_are_scaled_per_row() -> None:
    m = model()
    J = observability_jacobian(m, 80.0, 70.0, -800.0)
    smax, smin = singular_values(J, rate_scale(m, 80.0, 70.0))
    assert 0.1 < smin <= smax < 10.0  # the scaled Jacobian is O(1)
