"""The paper's measurement-feedback claims (Figs. 7 and 8) in the closed loop, and the
observability check along a run."""

import json
import subprocess
import sys

import numpy as np

from scenarios.reader import load
from tools.sim.offline import bus_quantiser, simulate

from .helpers import run_builtin


def _last_second_of_braking(c):
    active = np.flatnonzero((c["mode"] == 1) & (c["v_mps"] > 1.0))
    end = c["t_s"][active[-1]]
    return (c["t_s"] > end - 1.0) & (c["t_s"] <= end) & (c["mode"] == 1)


def test_fig7_ekf_believes_the_target_while_the_true_slip_misses_it():
    c = run_builtin("paper-fig7").columns
    m = _last_second_of_braking(c)
    assert np.all(np.abs(c["slip_est"][m] - (-0.12)) < 0.005)  # "the controller thinks the slip is at the desired value"
    assert np.all(np.abs(c["slip"][m] - (-0.12)) > 0.02)  # ... while it is not
    rel = (c["v_est_mps"] - c["v_mps"]) / c["v_mps"]
    steady = (c["t_s"] > 0.5) & (c["mode"] == 1) & (c["v_mps"] > 2.0)
    assert np.all(rel[steady] > 0.02)  # a steady error of the vehicle-speed estimate
    assert np.all(np.abs(c["omega_w_radps"] - c["omega_w_est_radps"])[steady] < 0.05)  # the wheel is tracked


def test_fig7_error_vanishes_with_the_models_peak_equal_to_the_roads():
    doc = load("paper-fig7").with_values("observer", mu_p_model=0.8)
    c = simulate(doc, quantiser=bus_quantiser()).columns
    steady = (c["t_s"] > 0.5) & (c["mode"] == 1) & (c["v_mps"] > 2.0)
    rel = np.abs(c["v_est_mps"] - c["v_mps"]) / c["v_mps"]
    assert np.all(rel[steady] < 0.002)
    assert np.all(np.abs(c["slip"][steady] - (-0.12)) < 0.005)


def test_fig7_trace_has_the_covariance():
    c = run_builtin("paper-fig7").columns
    assert np.all(np.isfinite(c["P11"])) and np.all(c["P11"] > 0) and np.all(c["P22"] > 0)
    assert np.all(c["P11"] * c["P22"] - c["P12"] ** 2 > 0)


def test_fig8_sliding_observer_tracks_the_vehicle_speed_from_a_wrong_start():
    c = run_builtin("paper-fig8").columns
    assert abs(c["v_est_mps"][0] / c["v_mps"][0] - 1.1) < 0.03  # started 10 % high
    m = (c["t_s"] >= 0.5) & (c["mode"] == 1)
    rel = np.abs(c["v_est_mps"] - c["v_mps"]) / c["v_mps"]
    assert np.all(rel[m] < 0.02)


def test_fig8_true_slip_settles_within_002_of_each_target():
    c = run_builtin("paper-fig8").columns
    for start, end, target in ((0.5, 1.0, -0.2), (1.5, None, -0.1)):
        m = (c["t_s"] >= start) & (c["mode"] == 1) & (c["v_mps"] > 1.0)
        if end is not None:
            m &= c["t_s"] < end
        assert np.all(c["slip_target"][m] == target)
        assert np.all(np.abs(c["slip"][m] - target) <= 0.02)


def test_observability_command_finds_rank_two_along_the_run_and_the_b7_drop():
    r = subprocess.run([sys.executable, "-m", "tools.cli", "observability", "--scenario", "paper-fig8", "--json"],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["points"] > 1000 and rep["rank2_points"] == rep["points"] and rep["rank_drops_at_s"] == []
    assert rep["max_rel_diff_numeric_vs_analytic"] < 1e-5
    assert rep["peak_with_B7_input"]["rank"] == 1 and rep["peak_with_B7_input"]["rank_with_u_1pct_off"] == 2
