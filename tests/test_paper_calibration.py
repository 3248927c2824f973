"""The calibrated scenarios reproduce the paper's stated numbers for Figs. 5, 6 and 8
(docs/MODEL.md, section 8), and the paper's constant-gain observer works on Fig. 8 only
with its curve matching the road (the analysis of section 8.3)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from scenarios.reader import load
from tools.analysis.paper_figures import ROWS, figure_numbers, paper_points
from tools.sim.offline import bus_quantiser, simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "docs" / "figures"))
from make_observer_gains import equilibrium_error  # noqa: E402


def _numbers(fig: int, doc):
    r = simulate(doc, quantiser=bus_quantiser())
    ctrl = r.ecu_cfg.core.controller.p
    T_max = min(ctrl.T_max, r.plant_cfg.actuator.T_max)
    return r, figure_numbers(fig, r.columns, phi=ctrl.phi, T_max=T_max, g=r.plant_cfg.vehicle.g, stopped=r.stopped)


def test_fig5_calibrated_decelerates_at_056_g_and_reaches_slowly_at_the_torque_limit():
    r, n = _numbers(5, load("paper-fig5-calibrated"))
    assert abs(n["decel_first_second_g"] - 0.56) <= 0.056  # the paper: about 0.56 g; +-10 %
    assert n["reach_layer_s"] > 0.1  # "larger than |s(0)| / eta ~ 0.1 s"
    assert n["at_limit_while_reaching"] >= 0.95  # "due to the fact that the control input is limited"
    assert r.plant_cfg.actuator.T_max == 1000.0  # at the paper's limit
    assert r.stopped


def test_fig5_physical_defaults_are_unchanged():
    _, n = _numbers(5, load("paper-fig5"))
    assert n["decel_first_second_g"] > 0.7 and n["reach_layer_s"] < 0.05  # the gap the calibration closes


def test_fig6_calibrated_reaches_in_about_01_s_and_rides_through_the_disturbances():
    r, n = _numbers(6, load("paper-fig6-calibrated"))
    assert 0.07 <= n["settle_s"] <= 0.13  # "reached in approximately 0.1 s"
    assert n["slip_dev_b2N"] <= 0.005  # b2N +-10 %: "no significant deviations"
    assert n["slip_dev_icy"] <= 0.01  # icy patch: "the wheel slip is unaffected"
    assert n["step_settle_s"] < 0.1  # "reached again in less than 0.1 s"
    assert r.stopped


def test_fig8_calibrated_runs_the_papers_constant_gain_observer_and_tracks_from_05_s():
    doc = load("paper-fig8-calibrated")
    r, n = _numbers(8, doc)
    obs = r.ecu_cfg.core.observer.params
    assert obs.adapt is False and obs.h1 is not None and obs.k1 is not None and obs.phi == 0.0
    assert r.stopped
    assert n["v_err_max"] < 0.02  # |v_est - v| / v from 0.5 s on
    assert n["slip_err_max"] < 0.02
    c = r.columns
    # the wrong start: 1.1 x the first wheel speed (0.98 v at slip -0.02), one period in
    assert c["v_est_mps"][0] / c["v_mps"][0] > 1.07


@pytest.mark.parametrize("rho", [0.0, 1.0, 2.5, 5.0])
def test_fig8_with_the_model_peak_07_no_constant_gain_converges(rho):
    """With the observer's curve peaking at 0.7 on the 0.8 road the error from 0.5 s on
    stays at the gain-independent equilibrium of section 8.3 (about 6 % on -0.2)."""
    doc = load("paper-fig8-calibrated")
    o = doc.data["observer"]
    h2, k2 = float(o["h2"].split()[0]), float(o["k2"].split()[0])
    doc = doc.with_values("observer", mu_p_model=0.7, h1=f"{rho * h2} 1/s", k1=f"{rho * k2} rad/s^2")
    _, n = _numbers(8, doc)
    predicted = abs(equilibrium_error(0.2, 0.7, 0.8, 0.29))
    assert n["v_err_max"] > 0.02
    if rho >= 1.0:  # fast enough to have settled at the equilibrium within the -0.2 second
        assert n["v_err_max"] == pytest.approx(predicted, abs=0.01)


def test_the_matched_ratio_leaves_the_initial_error():
    doc = load("paper-fig8-calibrated")
    veh = doc.data["vehicle"]
    r_w = float(veh["r_w"].split()[0])
    b1N = 9.81 / r_w
    b2N = r_w * float(veh["M_v"].split()[0]) * 9.81 / 4 / float(veh["J_w"].split()[0])
    rho = -b1N / b2N
    doc = doc.with_values("observer", h1=f"{rho * 100} 1/s", k1=f"{rho * 500} rad/s^2")
    _, n = _numbers(8, doc)
    assert n["v_err_max"] > 0.08  # neutral: the 10 % start never decays


def test_equilibrium_error_is_zero_with_the_roads_curve_and_grows_with_slip():
    assert equilibrium_error(0.2, 0.8, 0.8, 0.29) == pytest.approx(0.0, abs=1e-12)
    e = [equilibrium_error(x, 0.7, 0.8, 0.29) for x in (0.05, 0.1, 0.2)]
    assert 0 < e[0] < e[1] < e[2]
    assert math.isnan(equilibrium_error(0.29, 0.9, 0.5, 0.29))  # the road cannot give the model's force


def test_paper_points_have_sources_and_the_report_rows_are_measured():
    pts = paper_points()
    assert {p.figure for p in pts} == {5, 6, 7, 8}
    assert all(p.source and p.how in ("stated", "derived", "tick") for p in pts)
    decel = [p for p in pts if p.quantity == "decel_first_second_g"]
    assert decel and decel[0].value == 0.56
    t = np.arange(0, 2.5, 1e-3)
    cols = {"t_s": t, "v_mps": 25 - 5 * t, "slip": np.full_like(t, -0.12), "slip_target": np.full_like(t, -0.12),
            "s": np.zeros_like(t), "brake_torque_nm": np.full_like(t, 900.0), "brake_torque_cmd_nm": np.full_like(t, 900.0),
            "v_est_mps": 25 - 5 * t, "slip_est": np.full_like(t, -0.12)}  # fmt: skip
    for fig in (5, 6, 7, 8):
        n = figure_numbers(fig, cols, phi=0.02, T_max=1000.0, g=9.81, stopped=True)
        assert all(key in n for f, key, *_ in ROWS if f == fig)
