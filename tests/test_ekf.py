"""The EKF of eqs. (31)-(33): algebra, convergence, the paper's Fig. 7 point, robustness."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.ekf import EkfParams, EkfState, ExtendedKalmanFilter, expm2
from ecu.model import NominalModel, slip

from .truth_plant import Car, Sensor, run

LAMBDA_PS = (0.17, 0.2, 0.25)
CAR = Car()


def ekf(mu_p: float = 0.7, lambda_p: float = 0.2, **kw: float) -> ExtendedKalmanFilter:
    return ExtendedKalmanFilter(EkfParams(CAR.model(mu_p, lambda_p), **kw))


def assert_spd(s: EkfState) -> None:
    assert s.P11 > 0.0 and s.P22 > 0.0
    assert s.P11 * s.P22 - s.P12 * s.P12 > 0.0


# --- algebra -----------------------------------------------------------------------------


def expm_ref(A: np.ndarray) -> np.ndarray:
    """Reference expm: scaling and squaring of a 30-term Taylor series (numpy only; scipy is
    not a test dependency of the project)."""
    k = max(0, int(np.ceil(np.log2(max(np.abs(A).sum(axis=1).max(), 1e-300)))) + 1)
    B = A / 2.0**k
    E = np.eye(2)
    term = np.eye(2)
    for i in range(1, 30):
        term = term @ B / i
        E = E + term
    for _ in range(k):
        E = E @ E
    return E


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-20.0, 5.0), min_size=4, max_size=4))
def test_expm2_matches_reference(a: list[float]) -> None:
    A = np.array(a).reshape(2, 2)
    ref = expm_ref(A)
    got = np.array(expm2(*a)).reshape(2, 2)
    assert np.allclose(got, ref, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(ref).max()))


@pytest.mark.parametrize(
    "A",
    [
        (0.0, 0.0, 0.0, 0.0),  # zero
        (-0.1, 0.1, 0.1, -0.1),  # det = 0: the wheel model's Jacobian with C_v = 0
        (-3.0, 1.0, 0.0, -3.0),  # repeated eigenvalue, defective
        (0.0, 1.0, -1.0, 0.0),  # complex eigenvalues
        (-9.0, 9.0, 9.0, -9.0),  # stiff (low speed)
    ],
)
def test_expm2_special_cases(A: tuple[float, float, float, float]) -> None:
    ref = expm_ref(np.array(A).reshape(2, 2))
    assert np.allclose(np.array(expm2(*A)).reshape(2, 2), ref, atol=1e-12)


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
@pytest.mark.parametrize(
    "x1,lam", [(83.0, -0.02), (83.0, -0.12), (60.0, -0.2), (40.0, -0.4), (5.0, -0.1), (50.0, 0.08)]
)
def test_model_jacobian_matches_central_differences(lambda_p: float, x1: float, lam: float) -> None:
    """F of eq. (33), the EKF's analytic Jacobian (NominalModel.jacobian)."""
    m = NominalModel(b1N=CAR.b1N, b2N=CAR.b2N, b3=CAR.b3, a1=1e-4, mu_p=0.7, lambda_p=lambda_p)  # drag on
    x2 = (1.0 + lam) * x1 if lam <= 0 else x1 / (1.0 - lam)
    h = 1e-6 * x1
    F = m.jacobian(x1, x2)
    d1p, d1m = m.derivatives(x1 + h, x2, 0.0), m.derivatives(x1 - h, x2, 0.0)
    d2p, d2m = m.derivatives(x1, x2 + h, 0.0), m.derivatives(x1, x2 - h, 0.0)
    fd = (
        (d1p[0] - d1m[0]) / (2 * h),
        (d2p[0] - d2m[0]) / (2 * h),
        (d1p[1] - d1m[1]) / (2 * h),
        (d2p[1] - d2m[1]) / (2 * h),
    )
    scale = max(abs(v) for v in F)
    for a, b in zip(F, fd):
        assert a == pytest.approx(b, abs=1e-6 * scale)


@pytest.mark.parametrize(
    "x1,lam,u,rtol",
    [(83.0, -0.12, -900.0, 1e-7), (30.0, -0.2, -800.0, 1e-7), (3.0, -0.1, -300.0, 1e-4), (1.2, -0.05, -100.0, 1e-4)],
)
def test_predict_mean_matches_fine_integration(x1: float, lam: float, u: float, rtol: float) -> None:
    """RK4 over 1 ms vs 1000 RK4 steps. At road speed one step is exact to 1e-7; at a few
    rad/s the wheel mode is a few 1/ms fast and the substeps keep it stable and within 1e-4."""
    f = ekf()
    m = f.params.model
    x2 = (1.0 + lam) * x1
    pred = f.predict(EkfState(x1, x2, 1.0, 0.0, 1.0), u)
    a, b = x1, x2
    h = 1e-6
    for _ in range(1000):
        k1 = m.derivatives(a, b, u)
        k2 = m.derivatives(a + 0.5 * h * k1[0], b + 0.5 * h * k1[1], u)
        k3 = m.derivatives(a + 0.5 * h * k2[0], b + 0.5 * h * k2[1], u)
        k4 = m.derivatives(a + h * k3[0], b + h * k3[1], u)
        a += h * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]) / 6
        b += h * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]) / 6
    assert pred.x1 == pytest.approx(a, rel=rtol)
    assert pred.x2 == pytest.approx(b, rel=rtol)


def test_covariance_prediction_is_phi_p_phit_plus_qt() -> None:
    f = ekf()
    m = f.params.model
    T = f.params.period_s
    s = EkfState(80.0, 70.0, 4.0, 0.5, 0.2)
    pred = f.predict(s, -800.0)
    Phi = expm_ref(np.array(m.jacobian(80.0, 70.0)).reshape(2, 2) * T)
    P = np.array([[4.0, 0.5], [0.5, 0.2]])
    ref = Phi @ P @ Phi.T + np.diag([f.params.q11, f.params.q22]) * T
    assert np.allclose([pred.P11, pred.P12, pred.P22], [ref[0, 0], ref[0, 1], ref[1, 1]], rtol=1e-10)


def test_update_is_the_kalman_update_with_h_0_1() -> None:
    f = ekf(r=0.04)
    s = EkfState(80.0, 70.0, 4.0, 0.5, 0.2)
    new = f.update(s, 70.3)
    P = np.array([[4.0, 0.5], [0.5, 0.2]])
    H = np.array([[0.0, 1.0]])
    K = P @ H.T / (H @ P @ H.T + 0.04)
    x = np.array([80.0, 70.0]) + (K * 0.3).ravel()
    Pn = (np.eye(2) - K @ H) @ P
    assert np.allclose([new.x1, new.x2], x)
    assert np.allclose([new.P11, new.P12, new.P22], [Pn[0, 0], Pn[0, 1], Pn[1, 1]])


# --- behaviour along runs ----------------------------------------------------------------


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
@pytest.mark.parametrize("factor", (1.1, 0.9))
def test_matched_model_converges_to_the_truth(lambda_p: float, factor: float) -> None:
    """Model = road (peak 0.8), no noise, 10 % wrong initial speed, slip held at -0.1
    (off the peak: at the peak x1 is not observable, App. B)."""
    r = run(ekf(0.8, lambda_p), lambda_p=lambda_p, slip_schedule=lambda t: -0.1, x1_hat0_factor=factor)
    e = r.rel_speed_error()
    assert np.abs(e[r.t >= 0.5]).max() < 1e-3
    assert np.abs(r.x2_hat - r.x2)[r.t >= 0.1].max() < 1e-3


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
def test_model_error_leaves_a_steady_vehicle_speed_error(lambda_p: float) -> None:
    """Fig. 7: road 0.8, model 0.7, slip -0.12. The wheel speed is tracked, the vehicle
    speed is not (the filter explains the extra force by a wrong slip), from a correct start."""
    r = run(ekf(0.7, lambda_p), lambda_p=lambda_p, slip_schedule=lambda t: -0.12)
    late = r.t >= 0.5
    assert np.abs(r.x2_hat - r.x2)[late].max() < 0.01
    assert np.abs(r.rel_speed_error()[late]).min() > 0.02


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
def test_in_the_loop_the_true_slip_misses_the_target(lambda_p: float) -> None:
    """Fig. 7(b): a slip loop fed by the EKF holds the slip it is told (-0.12) while the
    true slip sits about 0.02-0.03 lower in magnitude."""
    r = run(ekf(0.7, lambda_p), lambda_p=lambda_p, slip_schedule=lambda t: -0.12, feedback="estimate")
    late = r.t >= 1.0
    true_slip = ((r.x2 - r.x1) / r.x1)[late].mean()
    believed = ((r.x2_hat - r.x1_hat) / r.x1_hat)[late].mean()
    assert believed == pytest.approx(-0.12, abs=0.005)
    assert true_slip - believed > 0.015


@pytest.mark.parametrize(
    "sensor",
    [
        Sensor(sigma=0.05, seed=1),
        Sensor(sigma=0.2, quantum=0.005, seed=2),
        Sensor(teeth=48),
        Sensor(teeth=48, sigma=0.05, seed=3),
    ],
    ids=["noise0.05", "noise0.2+quant", "tonewheel48", "tonewheel48+noise"],
)
def test_survives_noise_quantisation_and_tone_wheel(sensor: Sensor) -> None:
    """Matched model, 10 % start error: still converges, to within 1 % (noise maps to x1
    through the curve, so this is looser than the noise-free 0.1 %)."""
    r = run(
        ekf(0.8, 0.2), lambda_p=0.2, slip_schedule=lambda t: -0.1, x1_hat0_factor=1.1, sensor=sensor, keep_states=True
    )
    assert np.all(np.isfinite(r.x1_hat)) and np.all(r.x1_hat >= 0.0) and np.all(r.x2_hat >= 0.0)
    assert np.abs(r.rel_speed_error()[r.t >= 0.5]).max() < 0.01
    for s in r.states:
        assert_spd(s)


def test_runs_to_a_stop_without_nan() -> None:
    r = run(ekf(0.7, 0.2), lambda_p=0.2, slip_schedule=lambda t: -0.12, duration_s=6.0, sensor=Sensor(teeth=48))
    assert r.x1[-1] * CAR.r_w < 0.6  # it did stop
    assert np.all(np.isfinite(r.x1_hat)) and np.all(r.x1_hat >= 0.0)


# --- no input breaks it ------------------------------------------------------------------

speeds = st.one_of(st.just(0.0), st.floats(0.0, 1e-3), st.floats(0.0, 5.0), st.floats(0.0, 400.0))


@settings(max_examples=500, deadline=None)
@given(
    x1=speeds,
    x2=speeds,
    y=st.one_of(speeds, st.floats(-10.0, 0.0), st.floats(0.0, 1e6)),
    u=st.one_of(st.floats(-5000.0, 500.0), st.floats(-1e12, 1e12), st.sampled_from([0.0, -1e300, 1e300])),
    p11=st.floats(1e-9, 1e5),
    p22=st.floats(1e-9, 1e5),
    rho=st.floats(-0.999, 0.999),
)
def test_never_nan_never_negative(
    x1: float, x2: float, y: float, u: float, p11: float, p22: float, rho: float
) -> None:
    f = ekf()
    s = EkfState(x1, x2, p11, rho * math.sqrt(p11 * p22), p22)
    for _ in range(3):
        s, est = f.step(s, y, u)
        for v in (est.x1, est.x2, s.P11, s.P12, s.P22):
            assert math.isfinite(v)
        assert est.x1 >= 0.0 and est.x2 >= 0.0
        assert_spd(s)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0.0, 200.0), st.floats(-3000.0, 0.0)), min_size=1, max_size=60),
    st.floats(0.0, 200.0),
)
def test_random_sequences_keep_p_positive_definite(seq: list[tuple[float, float]], x1_0: float) -> None:
    f = ekf()
    s = f.initial(seq[0][0], x1_0)
    for y, u in seq:
        s, est = f.step(s, y, u)
        assert_spd(s)
        assert math.isfinite(est.x1) and est.x1 >= 0.0


def test_non_finite_frame_is_ignored() -> None:
    f = ekf()
    s = f.initial(70.0, 80.0)
    for bad in (math.nan, math.inf):
        s2, est = f.step(s, bad, -800.0)
        assert s2 == s and est.x1 == 80.0
        s2, est = f.step(s, 70.0, bad)
        assert s2 == s


def test_slip_of_estimates_is_defined_at_standstill() -> None:
    f = ekf()
    s = f.initial(0.0, 0.0)
    s, est = f.step(s, 0.0, -1000.0)
    assert (est.x1, est.x2) == (0.0, 0.0)
    assert math.isfinite(slip(est.x1, est.x2))
