"""The sliding-mode controller and the paper's full-state-feedback claims (Figs. 5 and 6)."""

import numpy as np
import pytest

from ecu.model import NominalModel
from ecu.sliding_controller import Bounds, ControllerState, SlidingController, SlidingControllerParams

from .helpers import run_builtin, sign_changes


def params(**kw) -> SlidingControllerParams:
    base = dict(
        b1N=Bounds.around(32.7, 0.28), b2N=Bounds.around(1103.6, 0.28), b3=Bounds.around(1.0, 0.28),
        C_v=Bounds(0.0, 0.0), r_w_over_M_v=0.3 / 1500, mu_p_nominal=0.7, lambda_p=0.17, mu_p_min=0.5,
        mu_p_max=0.9, eta=1.5, phi=0.02, zeta=1.0, T_max=2000.0, period_s=1e-3,
    )  # fmt: skip
    base.update(kw)
    return SlidingControllerParams(**base)


def test_bounds_geometric_mean_and_beta():
    b = Bounds(2.0, 8.0)
    assert b.estimate == pytest.approx(4.0) and b.beta == pytest.approx(2.0)
    assert Bounds(0.0, 0.0).beta == 1.0


def test_F_bounds_the_model_error_for_any_peak_in_range():
    """|f - f_hat| <= F (App. A) for true parameters anywhere within their bounds."""
    p = params()
    ctl = SlidingController(p)
    m = ctl.model
    rng = np.random.default_rng(1)
    for _ in range(2000):
        x1 = rng.uniform(3, 90)
        lam = rng.uniform(-0.4, 0.0)
        b1, b2 = rng.uniform(p.b1N.lo, p.b1N.hi), rng.uniform(p.b2N.lo, p.b2N.hi)
        true = NominalModel(b1, b2, 1.0, 0.0, rng.uniform(p.mu_p_min, p.mu_p_max), p.lambda_p)
        f = -(b2 + (1 + lam) * b1) * true.mu(lam) / x1
        f_hat = -(m.b2N + (1 + lam) * m.b1N) * m.mu(lam) / x1
        assert abs(f - f_hat) <= ctl.bound_F(x1, lam, m.mu(lam)) + 1e-12


def test_torque_request_stays_within_limits():
    ctl = SlidingController(params(T_max=1000.0))
    st = ControllerState()
    for x2 in np.linspace(0, 90, 50):
        st, out = ctl.step(st, 80.0, x2, -0.12, limit_nm=700.0)
        assert 0.0 <= out.brake_torque_nm <= 700.0


def test_gain_is_limited_where_the_discrete_loop_needs_it():
    ctl = SlidingController(params())
    _, fast = ctl.step(ControllerState(), 80.0, 70.0, -0.12)
    _, slow = ctl.step(ControllerState(), 3.0, 2.6, -0.12)
    assert not fast.k_limited and fast.k * 1e-3 / 0.02 < 1.0
    assert slow.k_limited and slow.k == pytest.approx(1.0 * 0.02 / 1e-3)


# The paper's claims, measured on the built-in scenarios.


def test_fig5_slip_reaches_target_within_1s_and_holds_until_1mps():
    c = run_builtin("paper-fig5").columns
    err = np.abs(c["slip"] - (-0.12))
    inside = np.flatnonzero(err <= 0.005)
    assert inside.size and c["t_s"][inside[0]] <= 1.0
    hold = (c["t_s"] >= c["t_s"][inside[0]]) & (c["v_mps"] >= 1.0)
    assert np.all(err[hold] <= 0.005)


def test_fig5_torque_is_smooth_and_deceleration_reported():
    run = run_builtin("paper-fig5")
    c = run.columns
    s_in = np.abs(c["s"]) < 0.02
    rate = np.diff(c["brake_torque_cmd_nm"])[s_in[1:] & s_in[:-1] & (c["v_mps"][1:] > 1.0)]
    assert sign_changes(rate, eps=10.0) <= 20  # no chattering inside the layer (see below)
    decel_g = (c["v_mps"][0] - c["v_mps"][1000]) / 9.81
    # At a held slip of -0.12 on the paper's curve (road 0.8, lambda_p 0.17) the car decelerates
    # at mu(-0.12) g = 0.75 g; the paper's 0.56 g is discussed in the README.
    assert 0.70 < decel_g < 0.76


def test_fig6_reaching_tracking_through_disturbances_and_target_step():
    c = run_builtin("paper-fig6").columns
    t, err, sat = c["t_s"], np.abs(c["slip"] - c["slip_target"]), c["saturated"] > 0
    first = np.flatnonzero(err <= 0.005)[0]
    assert t[first] <= 0.1
    through = (t >= 0.4) & (t < 2.1) & ~sat
    assert np.all(err[through] <= 0.01)
    step = np.flatnonzero(t >= 2.1)[0]
    assert c["slip_target"][step] != c["slip_target"][step - 1]
    again = np.flatnonzero(err[step:] <= 0.005)[0]
    assert t[step + again] - t[step] <= 0.1


def test_reaching_time_respects_s0_over_eta_when_not_saturated():
    run = run_builtin("paper-fig6")  # T_max 2000 N m: the torque never saturates
    c = run.columns
    assert not np.any(c["saturated"] > 0)
    s0 = abs(c["s"][0])
    reached = np.flatnonzero(np.abs(c["s"]) <= run.ecu_cfg.core.controller.p.phi)[0]
    assert c["t_s"][reached] <= s0 / 1.5


@pytest.mark.parametrize("name", ["paper-fig5", "paper-fig6"])
def test_no_chattering_inside_the_layer(name):
    c = run_builtin(name).columns
    inside = (np.abs(c["s"]) < 0.02) & (c["v_mps"] > 1.0)
    rate = np.diff(c["brake_torque_cmd_nm"])
    both = inside[1:] & inside[:-1]
    # Sign changes of dT/dt: a chattering loop flips every period with an amplitude of
    # k x1 / b3 (hundreds of N m). Steps below 10 N m (about 1 % of the torque) are the
    # bus's rounding of wheel and reference speed fed back, not the switching law.
    assert sign_changes(rate[both], eps=10.0) <= 40


@pytest.mark.parametrize("name", ["paper-fig5", "paper-fig6"])
def test_no_chattering_without_bus_rounding(name):
    from scenarios.reader import load
    from tools.sim.offline import simulate

    c = simulate(load(name)).columns  # exact values: the controller's own smoothness
    inside = (np.abs(c["s"]) < 0.02) & (c["v_mps"] > 1.0)
    rate = np.diff(c["brake_torque_cmd_nm"])
    assert sign_changes(rate[inside[1:] & inside[:-1]], eps=1e-3) <= 40


@pytest.mark.parametrize("name", ["dry", "wet", "snow", "ice"])
def test_surface_stops_come_close_to_the_physical_limit(name):
    run = run_builtin(name)
    c = run.columns
    assert run.stopped
    veh = run.plant_cfg.vehicle
    cm, v0, mu = veh.C_v / veh.M_v, c["v_mps"][0], c["mu_peak_road"][0]
    limit_with_drag = np.log1p(cm * v0**2 / (mu * veh.g)) / (2 * cm)  # best stop: peak adhesion and drag
    ratio = c["distance_m"][-1] / limit_with_drag
    assert 0.99 < ratio < 1.1  # a fixed target, off the surface's own peak slip, costs a few %


@pytest.mark.parametrize("name", ["snow", "ice"])
@pytest.mark.parametrize("seed", [1, 2])
def test_a_stale_integral_never_keeps_the_brake_off(name, seed):
    """With sensor noise on low adhesion the wheel can spin up out of the layer while z holds
    the torque at 0; z must unwind (it did not: the car rolled on at 1-2 m/s with the brake off)."""
    from scenarios.reader import load
    from tools.sim.offline import bus_quantiser, simulate

    doc = load(name).with_values("observer", feedback="state").with_values("sensor", noise_std="0.1 rad/s")
    run = simulate(doc, quantiser=bus_quantiser(), seed=seed)
    assert run.stopped
