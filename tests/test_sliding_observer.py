"""The sliding observer of eq. (36): the implicit injection, the matched (equivalent-control)
x1 injection, the road-adaptive correction, the paper's Fig. 8 run, robustness."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.sliding_observer import SlidingObserver, SlidingObserverParams, SlidingObserverState

from .truth_plant import Car, Sensor, fig8_schedule, run

LAMBDA_PS = (0.17, 0.2, 0.25)
CAR = Car()


def smo(lambda_p: float = 0.2, mu_p: float = 0.7, **kw: object) -> SlidingObserver:
    return SlidingObserver(SlidingObserverParams(CAR.model(mu_p, lambda_p), **kw))  # type: ignore[arg-type]


def assert_spd(s: SlidingObserverState) -> None:
    assert s.P11 > 0.0 and s.P22 > 0.0 and s.P11 * s.P22 - s.P12 * s.P12 > 0.0


# --- the test's own plant ----------------------------------------------------------------


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
def test_truth_plant_holds_slip_and_decelerates_at_mu_g(lambda_p: float) -> None:
    r = run(smo(lambda_p), lambda_p=lambda_p, slip_schedule=lambda t: -0.1, duration_s=1.0)
    late = r.t >= 0.3
    slip = (r.x2 - r.x1) / r.x1
    assert np.abs(slip[late] + 0.1).max() < 1e-3
    mu = 0.8 * 2 * lambda_p * 0.1 / (lambda_p**2 + 0.01)
    decel = -np.diff(r.x1)[late[1:]].mean() / 1e-3 * CAR.r_w
    assert decel == pytest.approx(mu * 9.81, rel=1e-3)


# --- the discrete injection --------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(
    a=st.floats(-50.0, 50.0),
    h2=st.floats(0.0, 5000.0),
    k2=st.floats(0.0, 1e4),
    phi=st.one_of(st.just(0.0), st.floats(1e-3, 10.0)),
)
def test_implicit_injection_solves_backward_euler(a: float, h2: float, k2: float, phi: float) -> None:
    """e2 = a - T (h2 e2 + k2 sw(e2)) with sw = sat(e2/phi), or sign's set value at phi = 0."""
    if h2 == 0.0 and k2 == 0.0 and phi == 0.0:
        return
    m = CAR.model(0.7, 0.2)
    ob = SlidingObserver(SlidingObserverParams(m, h2=h2, k2=k2, phi=phi, adapt=False))
    T = 1e-3
    x1, x2, u = 80.0, 72.0, -500.0
    F2 = m.derivatives(x1, x2, u)[1]
    y = x2 + T * F2 - a  # so that the model alone would leave the error a
    s0 = ob.initial(x2, x1)._replace(x1=x1, x2=x2)
    s1, est = ob.step(s0, y, u)
    e2 = est.x2 - y
    if phi > 0.0:
        sw = max(-1.0, min(1.0, e2 / phi))
        assert e2 == pytest.approx(a - T * (h2 * e2 + k2 * sw), abs=1e-9 * (1 + abs(a)))
    else:
        if abs(a) <= T * k2:
            assert e2 == pytest.approx(0.0, abs=1e-12)  # exact discrete sliding, no chattering
        else:
            assert e2 == pytest.approx((a - T * k2 * math.copysign(1.0, a)) / (1 + T * h2))


@pytest.mark.parametrize("phi", [0.0, 4.0])
def test_no_numerical_chattering(phi: float) -> None:
    """Even with sign (phi = 0) the implicit step keeps e2 smooth: no +-k2 T limit cycle."""
    r = run(smo(phi=phi, adapt=False), slip_schedule=lambda t: -0.1, duration_s=1.0)
    e2 = (r.x2_hat - r.x2)[r.t >= 0.2]
    assert np.abs(e2).max() < 0.5
    assert np.abs(np.diff(e2)).max() < 0.01  # the explicit form jumps by k2 T = 1.5 rad/s


# --- the equivalent control and why the correction is needed -----------------------------


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
def test_matched_injection_makes_x1_blind_to_the_mu_error(lambda_p: float) -> None:
    """k1 = -(b1N/b2N) k2, h1 = -(b1N/b2N) h2, no correction: on the surface x1_hat integrates
    the true deceleration (road 0.8, model 0.7, slip -0.2 then -0.1) -- so the initial
    10 % error neither grows nor decays (it is constant in rad/s)."""
    r = run(smo(lambda_p, adapt=False), lambda_p=lambda_p, slip_schedule=fig8_schedule, x1_hat0_factor=1.1)
    err = r.x1_hat - r.x1
    assert np.abs(err - 0.1 * r.x1[0]).max() < 0.02 * 0.1 * r.x1[0]


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
def test_plain_model_injection_drifts_with_the_mu_error(lambda_p: float) -> None:
    """k1 = h1 = 0 (x1 left to the model): correct start, yet the x1 estimate runs away,
    because |mu_road(-0.2)| ~ 0.8 exceeds anything the 0.7 model can produce."""
    r = run(smo(lambda_p, adapt=False, k1=0.0, h1=0.0), lambda_p=lambda_p, slip_schedule=fig8_schedule)
    assert np.abs(r.rel_speed_error()[r.t >= 1.0]).max() > 0.05


# --- the paper's Fig. 8 run --------------------------------------------------------------


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
@pytest.mark.parametrize("factor", (1.1, 0.9))
def test_fig8_tracks_vehicle_speed_from_a_wrong_start(lambda_p: float, factor: float) -> None:
    """Slip -0.2 then -0.1 at 1 s, road 0.8, model 0.7, 10 % wrong initial speed:
    |v_est - v| / v < 2 % from 0.5 s on (found: < 1 %), and the road peak is identified."""
    r = run(smo(lambda_p), lambda_p=lambda_p, slip_schedule=fig8_schedule, x1_hat0_factor=factor, keep_states=True)
    e = r.rel_speed_error()
    assert abs(e[0]) > 0.05  # it did start wrong
    assert np.abs(e[r.t >= 0.5]).max() < 0.02
    assert np.abs(e[r.t >= 1.2]).max() < 0.002  # the slip step carries the rest of the information
    assert np.abs(r.x2_hat - r.x2)[r.t >= 0.05].max() < 0.5
    assert r.states[-1].mu_p == pytest.approx(0.8, abs=0.01)


@pytest.mark.parametrize("lambda_p", LAMBDA_PS)
def test_fig8_in_the_loop_the_believed_slip_is_the_true_slip(lambda_p: float) -> None:
    """Against the EKF's Fig. 7 failure: a slip loop on the observer's estimate sees the slip
    the wheel really has (the loop's own offset is the simple test controller's)."""
    r = run(
        smo(lambda_p), lambda_p=lambda_p, slip_schedule=fig8_schedule, feedback="estimate", x1_hat0_factor=1.1
    )
    late = r.t >= 0.5
    true_slip = (r.x2 - r.x1) / r.x1
    believed = (r.x2_hat - r.x1_hat) / r.x1_hat
    assert np.abs(true_slip - believed)[late].max() < 0.015
    assert np.abs(r.rel_speed_error()[late]).max() < 0.02


@pytest.mark.parametrize(
    "sensor,bound",
    [
        (Sensor(sigma=0.05, seed=1), 0.02),
        (Sensor(sigma=0.1, seed=2), 0.02),
        (Sensor(sigma=0.2, quantum=0.005, seed=3), 0.02),
        (Sensor(teeth=48), 0.025),
        (Sensor(teeth=48, sigma=0.05, seed=4), 0.025),
    ],
    ids=["noise0.05", "noise0.1", "noise0.2+quant", "tonewheel48", "tonewheel48+noise"],
)
def test_fig8_survives_noise_quantisation_and_tone_wheel(sensor: Sensor, bound: float) -> None:
    """The tone wheel's period measurement lags half a tooth (0.8 ms at 80 rad/s) while the
    brake goes on in a few ms: the force seen in the first windows is off, and that error
    is held until the slip step at 1 s (found: 1.7 %; 1.3 % with noise alone)."""
    for lambda_p in LAMBDA_PS:
        for factor in (1.1, 0.9):
            r = run(
                smo(lambda_p),
                lambda_p=lambda_p,
                slip_schedule=fig8_schedule,
                x1_hat0_factor=factor,
                sensor=sensor,
                keep_states=True,
            )
            assert np.all(np.isfinite(r.x1_hat)) and np.all(r.x1_hat >= 0.0)
            assert np.abs(r.rel_speed_error()[r.t >= 0.5]).max() < bound
            for s in r.states:
                assert_spd(s)


def test_icy_patch_goes_to_the_road_peak_not_to_the_speed() -> None:
    """Fig. 6's patch (road 0.8 -> 0.5 for 0.5 s) at constant slip: the gate reopens mu_p.
    At each edge a little of the jump goes to x1 (0.1-0.7 %: the first window across the
    edge mixes both roads and may fall short of the gate) and stays: at constant slip the
    split between road and speed is not observable."""
    road = lambda t: 0.5 if 1.5 <= t < 2.0 else 0.8  # noqa: E731
    for lambda_p in LAMBDA_PS:
        kw = dict(lambda_p=lambda_p, road_mu_p=road, slip_schedule=fig8_schedule, duration_s=2.5)
        r = run(smo(lambda_p), x1_hat0_factor=1.1, keep_states=True, **kw)
        assert np.abs(r.rel_speed_error()[r.t >= 0.5]).max() < 0.02
        assert r.states[1950].mu_p == pytest.approx(0.5, abs=0.02)
        assert r.states[-1].mu_p == pytest.approx(0.8, abs=0.04)
        # without the gate the drop is blamed on the speed
        r = run(smo(lambda_p, gate=math.inf), **kw)
        assert np.abs(r.rel_speed_error()[r.t >= 1.6]).max() > 0.03


@pytest.mark.parametrize("lambda_p", (0.17, 0.25))
@pytest.mark.parametrize("seed", (1, 2))
def test_steady_slip_with_sensor_noise_does_not_drift(lambda_p: float, seed: int) -> None:
    """8 s at slip -0.12 on a 0.2 road (snow's peak) with 0.1 rad/s noise: in steady slip x1
    is held by the matched integration, and the corrections must not walk it. With fixed
    3 ms windows and a constant q_x1 the gain's noise, correlated with the residual's, moved
    x1_hat by 2.1-2.3 rad/s after the first second; now < 0.09 (bound: 0.3 rad/s, 0.1 m/s)."""
    r = run(
        smo(lambda_p),
        lambda_p=lambda_p,
        road_mu_p=0.2,
        slip_schedule=lambda t: -0.12,
        duration_s=8.0,
        sensor=Sensor(sigma=0.1, seed=seed),
    )
    err = r.x1_hat - r.x1
    late = r.t >= 1.0
    assert np.abs(err[late] - err[late][0]).max() < 0.3


@pytest.mark.slow
@pytest.mark.parametrize("surface,limit_m", [("snow", 160.6), ("ice", 548.8)])
def test_in_the_loop_with_sensor_noise_tracks_and_stops(surface: str, limit_m: float) -> None:
    """The report's robustness case: the ECU runs on this observer (model peak 0.7) on
    Burckhardt's snow and ice with 0.1 rad/s wheel-speed noise. Before the windows followed
    the slip: RMS v error 7.9 and 11.5 m/s, the brake released, no stop. Now at most 0.18
    m/s over four noise seeds (0.16 and 0.13 without noise: the bias of the curve's shape);
    the bound, 0.35 m/s, is twice the worst of those and a twentieth of the failure. The
    stop must come within 5 % of the physical limit with drag (the report's; found +1.5 %
    and +0.1 %). Seed 0, the report's: with other seeds the stop can still fail below about
    1.5 m/s, with the estimate right, when the controller's integral (frozen outside its
    boundary layer at |z| > k) holds the brake off -- state feedback does the same."""
    from scenarios.reader import load
    from tools.sim.offline import bus_quantiser, simulate

    doc = load(surface).with_values("observer", feedback="sliding", mu_p_model=0.7)
    doc = doc.with_values("sensor", noise_std="0.1 rad/s").with_values("controller", kind="paper")  # the report's
    r = simulate(doc, quantiser=bus_quantiser())
    c = r.columns
    active = (c["mode"] == 1) & (c["v_mps"] > 1.0)
    rms = float(np.sqrt(np.mean((c["v_est_mps"][active] - c["v_mps"][active]) ** 2)))
    assert rms < 0.35
    assert r.stopped
    assert c["distance_m"][-1] < 1.05 * limit_m


def test_runs_to_a_stop_without_nan() -> None:
    sensor = Sensor(teeth=48, sigma=0.05)
    r = run(smo(), slip_schedule=fig8_schedule, x1_hat0_factor=1.1, duration_s=6.0, sensor=sensor)
    assert r.x1[-1] * CAR.r_w < 0.6  # it did stop
    assert np.all(np.isfinite(r.x1_hat)) and np.all(r.x1_hat >= 0.0)
    fast = r.x1 * CAR.r_w > 3.0  # a tone wheel at walking pace updates every 40 ms
    assert np.abs(r.rel_speed_error()[fast & (r.t >= 0.5)]).max() < 0.035


# --- no input breaks it ------------------------------------------------------------------

speeds = st.one_of(st.just(0.0), st.floats(0.0, 1e-3), st.floats(0.0, 5.0), st.floats(0.0, 400.0))


@settings(max_examples=500, deadline=None)
@given(
    x1=speeds,
    x2=speeds,
    mu_p=st.floats(0.05, 1.5),
    y=st.one_of(speeds, st.floats(-10.0, 0.0), st.floats(0.0, 1e6)),
    u=st.one_of(st.floats(-5000.0, 500.0), st.floats(-1e12, 1e12), st.sampled_from([0.0, -1e300, 1e300])),
    p11=st.floats(1e-9, 1e5),
    p22=st.floats(1e-9, 1.0),
    rho=st.floats(-0.999, 0.999),
    n=st.integers(0, 2),
)
def test_never_nan_never_negative(
    x1: float, x2: float, mu_p: float, y: float, u: float, p11: float, p22: float, rho: float, n: int
) -> None:
    ob = smo()
    s = SlidingObserverState(x1, x2, mu_p, p11, rho * math.sqrt(p11 * p22), p22, n, 0.0, n * x2)
    for _ in range(4):  # crosses a correction window
        s, est = ob.step(s, y, u)
        for v in (est.x1, est.x2, *s[2:]):
            assert math.isfinite(v)
        assert est.x1 >= 0.0 and est.x2 >= 0.0
        assert_spd(s)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0.0, 200.0), st.floats(-3000.0, 0.0)), min_size=1, max_size=60),
    st.floats(0.0, 200.0),
)
def test_random_sequences_stay_finite(seq: list[tuple[float, float]], x1_0: float) -> None:
    ob = smo()
    s = ob.initial(seq[0][0], x1_0)
    for y, u in seq:
        s, est = ob.step(s, y, u)
        assert math.isfinite(est.x1) and est.x1 >= 0.0 and est.x2 >= 0.0
        assert_spd(s)
        assert 0.05 <= s.mu_p <= 1.5


def test_non_finite_frame_is_ignored() -> None:
    ob = smo()
    s = ob.initial(70.0, 80.0)
    for bad in (math.nan, math.inf, -math.inf):
        assert ob.step(s, bad, -800.0)[0] == s
        assert ob.step(s, 70.0, bad)[0] == s


def test_below_min_speed_it_follows_the_wheel() -> None:
    ob = smo()
    s = ob.initial(0.5, 0.8)
    s, est = ob.step(s, 0.3, -1000.0)
    assert (est.x1, est.x2) == (0.8, 0.3)
    s, est = ob.step(s, 0.0, -1000.0)
    assert (est.x1, est.x2) == (0.8, 0.0)


def test_one_correction_moves_the_slip_estimate_at_most_max_slip_step() -> None:
    """Free rolling truth (x1 = x2 = 80, no torque, no force), estimate 10 % high: the
    first correction's tangent step is long; the trust region caps it."""
    ob = smo()
    s = ob.initial(80.0, 88.0)
    lam0 = 80.0 / s.x1 - 1.0  # slip of x1_hat against the wheel
    x1_before = s.x1
    for _ in range(ob.params.window - 1):
        s, est = ob.step(s, 80.0, 0.0)
    assert abs(s.x1 - x1_before) < 0.05  # the matched integration alone hardly moves x1 here
    s, est = ob.step(s, 80.0, 0.0)  # this one ends the window and corrects
    lam1 = 80.0 / est.x1 - 1.0
    assert lam1 > lam0  # towards the truth (0)
    assert lam1 - lam0 <= 1.05 * ob.params.max_slip_step  # (the cap is on the linearised step)
    free = smo(max_slip_step=1.0)  # uncapped, the same window takes a much longer step
    s = free.initial(80.0, 88.0)
    for _ in range(free.params.window):
        s, est = free.step(s, 80.0, 0.0)
    assert 80.0 / est.x1 - 1.0 - lam0 > 2.0 * ob.params.max_slip_step


def test_predict_without_measurement_follows_the_model() -> None:
    ob = smo()
    m = ob.params.model
    s = ob.initial(70.0, 80.0)
    p = ob.predict(s, -800.0)
    d1, d2 = m.derivatives(80.0, 70.0, -800.0)
    assert p.x1 == pytest.approx(80.0 + 1e-3 * d1)
    assert p.x2 == pytest.approx(70.0 + 1e-3 * d2)
    assert p.P11 > s.P11 and p.n == 0
    for _ in range(200):  # a long drop-out stays finite and non-negative
        p = ob.predict(p, -3000.0)
    assert p.x2 >= 0.0 and math.isfinite(p.x1)


def test_gains_default_to_the_matched_ratio() -> None:
    ob = smo()
    ratio = CAR.b1N / CAR.b2N
    assert ob.k1 == pytest.approx(-ratio * ob.params.k2)
    assert ob.h1 == pytest.approx(-ratio * ob.params.h2)
    assert smo(k1=1.0, h1=2.0).k1 == 1.0
