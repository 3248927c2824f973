"""Below a few metres per second: the SMC's torque hold and the hand-over on the wheel's speed.

Towards standstill the speed estimate's error in slip grows (sensor noise, a 48-tooth tone
wheel), and in the envelope sweep the slip law lost the road there: after the jump to 0.2
on the paper's curve the car slowed from 2.5 to 1 m/s at a third of the road's peak, and
most of the stops that did not end within 15 s were those. Below ``[controller]
hold_speed`` the SMC holds the torque that held the slip on target above it (a constant
torque holds a constant tyre force on the curve's stable side, whatever the estimate), once
a probe has confirmed the speed. And a wheel read slower than ``[ecu] min_active_speed``
for half a second while the estimate is below 3 m/s hands the brake to the driver: the
estimate drifted high, and the car would roll on at the torque floor.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ecu.config import ecu_config
from ecu.core import EcuInput, EcuMode
from ecu.robust_smc import RobustSmc, RobustSmcState
from scenarios.overrides import apply_overrides, load_with
from scenarios.reader import ScenarioError, load
from tools.sim.offline import bus_quantiser, simulate
from tools.sweep.runs import expand
from tools.sweep.spec import load_spec
from tools.verify.envelope import document

SPEC = Path(__file__).resolve().parents[1] / "tools" / "sweep" / "envelope.toml"
DEMAND = 2500.0


def _smc() -> RobustSmc:
    ctl = ecu_config(document("dry", ())).core.controller
    assert isinstance(ctl, RobustSmc)
    return ctl


def _held(ctl: RobustSmc, t_f: float, confirmed: bool = True, mu: float = 0.45) -> RobustSmcState:
    """A state below the hold speed with ``t_f`` learnt above it, confirmed or not, on a road
    estimate ``mu`` (0.45: the paper's curve after the jump to 0.2 reads about that)."""
    return RobustSmcState(n_ok=500, mu_ref=mu, mu_f=mu, mu_c=mu, confirmed=confirmed, t_f=t_f)


def test_the_hold_keeps_the_torque_whatever_the_slip_estimate():
    ctl = _smc()
    x1 = 0.8 * ctl.r.hold_speed_radps
    st = _held(ctl, 400.0)
    for lam in (-0.02, -0.1, -0.3, -0.5, -0.05):  # the estimate's error in slip, not the wheel
        st, out = ctl.step(st, x1, (1.0 + lam) * x1, -0.1, mu_road=0.45)
        assert out.brake_torque_nm == pytest.approx(400.0), lam
    _, out = ctl.step(st, x1, 0.99 * x1, -0.1, limit_nm=300.0, mu_road=0.45)
    assert out.brake_torque_nm == pytest.approx(300.0)  # never above the driver's demand


def test_a_wheel_locking_under_the_hold_is_released_and_the_hold_cut():
    ctl = _smc()
    x1 = 0.8 * ctl.r.hold_speed_radps
    st, out = ctl.step(_held(ctl, 400.0), x1, 0.2 * x1, -0.1, mu_road=0.45)
    assert out.brake_torque_nm == 0.0 and st.n_rel == 1
    assert st.t_f == pytest.approx(ctl.r.hold_cut * 400.0)


def test_the_hold_waits_for_a_probe_that_confirms_the_speed():
    """Unconfirmed, the slip law runs (a speed estimate drifted low would start the hold with
    the car still fast: envelope draws on ice's curve after the jump to 0.2 locked above
    15 km/h for 1.5 s); the first step below the confirmation speed is that probe."""
    ctl = _smc()
    assert ctl.r.hold_speed_radps <= ctl.r.confirm_speed_radps
    x1 = 0.8 * ctl.r.hold_speed_radps
    st, out = ctl.step(_held(ctl, 400.0, confirmed=False), x1, 0.95 * x1, -0.1, mu_road=0.45)
    assert out.brake_torque_nm == 0.0 and st.n_rel == 1 and st.confirmed


def test_a_high_road_keeps_the_slip_law_without_a_probe():
    """On a road estimate of 0.7 and above (dry reads 1.17) neither the hold nor its
    probe: the probe cost the verify catalogue's dry stop 1.0030 -> 1.005, past bang-bang's
    1.004, and the slip law holds the slip there to the hand-over."""
    ctl = _smc()
    x1 = 0.8 * ctl.r.hold_speed_radps
    st = _held(ctl, 400.0, confirmed=False, mu=1.1)
    brakes = []
    for lam in (-0.12, -0.2, -0.05):
        st, out = ctl.step(st, x1, (1.0 + lam) * x1, -0.1, mu_road=1.1)
        brakes.append(out.brake_torque_nm)
        assert st.n_rel == 0 and not st.confirmed
    assert brakes[1] < brakes[0] < brakes[2]  # the slip law: less brake the deeper the slip


def test_the_hold_starts_only_from_a_torque_learnt_above_it():
    ctl = _smc()
    x1 = 0.8 * ctl.r.hold_speed_radps
    st = RobustSmcState(n_ok=500, confirmed=True)  # braking began below the hold speed
    for _ in range(300):
        st, _out = ctl.step(st, x1, 0.92 * x1, -0.1, mu_road=0.45)
    assert st.t_f == 0.0


def _draw(run_id: int):
    spec = load_spec(SPEC)
    run = next(r for r in expand(spec) if r.controller == "smc" and r.run_id == run_id)
    return run.document(spec.base), run.noise_seed


def _decel(run, hi: float, lo: float) -> float:
    """The mean deceleration [m/s^2] from ``hi`` to ``lo`` m/s (or the end)."""
    t, v = run.columns["t_s"], run.columns["v_mps"]
    i = int(np.flatnonzero(v < hi)[0])
    below = np.flatnonzero(v < lo)
    j = int(below[0]) if len(below) else len(v) - 1
    return float((v[i] - v[j]) / (t[j] - t[i]))


# Envelope sweep draws on the paper's curve at lambda_p 0.06 after the jump to 0.2 at 1 s
# (a locked wheel holds 12 % of the peak there) that did not stop within 15 s before:
# 1311: 1335 kg, 17 ms lag, 1 ms period, noise 0.22 rad/s; 704: 1221 kg, 14 ms, 1 ms, 0.14.
@pytest.mark.parametrize("run_id", [1311, 704])
def test_envelope_draws_that_rolled_on_below_3_m_s_now_stop(run_id):
    doc, seed = _draw(run_id)
    run = simulate(doc, quantiser=bus_quantiser(), seed=seed)
    assert run.stopped
    assert _decel(run, 2.4, 1.1) > 0.7 * 0.2 * 9.81
    # Without the hold, and without the lag bank that came after it (ecu.lag_bank), which
    # saves both without the hold too: the hold is what is tested here.
    sets = ['controller.hold_speed="0 m/s"', 'observer.lag_search="0 ms"']
    without = simulate(apply_overrides(doc, sets), quantiser=bus_quantiser(), seed=seed)
    assert _decel(without, 2.4, 1.1) < 0.5 * 0.2 * 9.81
    # Without them these draws rolled on past the 15 s end time until the reaching boost
    # took the law's rate after the approach (ecu.robust_smc); they stop now, but later.
    t_stop = float(run.columns["t_s"][-1])
    assert not without.stopped or float(without.columns["t_s"][-1]) > t_stop + 1.0


def _core(*sets: str):
    return ecu_config(load_with("dry", ['observer.feedback="sliding"', "sensor.teeth=48", *sets])).core


def _slow_wheel(x1_0: float, periods: int, *sets: str):
    """The core braking a wheel read at 1.5 rad/s (0.45 m/s) from a speed estimate x1_0."""
    core = _core(*sets)
    st = core.initial(x1_0, x1_0)
    out = None
    for _ in range(periods):
        st, out = core.step(st, EcuInput(1.5, True, DEMAND))
    return core, out


def test_a_slow_wheel_hands_the_brake_over_when_the_estimate_drifted_high():
    """An envelope draw (the paper's curve at lambda_p 0.30 after the jump to 0.9, 10 ms
    period): the estimate 3.4 times the car's 0.6 m/s held the brake at the floor for 11 s."""
    core, out = _slow_wheel(8.0, 20)
    assert out.mode is EcuMode.ABS_ACTIVE  # not yet: a wheel spinning up out of a lock
    n = int(round(core.p.slow_s / core.p.period_s))
    core, out = _slow_wheel(8.0, n - 1)
    assert out.mode is EcuMode.ABS_ACTIVE and out.estimate.x1 * core.p.r_w > core.p.min_active_speed_mps
    core, out = _slow_wheel(8.0, n)
    assert out.mode is EcuMode.PASSIVE and out.brake_torque_nm == DEMAND


def test_a_slow_wheel_of_a_fast_car_is_no_hand_over():
    core, out = _slow_wheel(60.0, 700)  # 18 m/s: a wheel that slow is locking, not the car
    assert out.mode is not EcuMode.PASSIVE


@pytest.mark.parametrize("kind", ["paper", "bangbang", "rule-based"])
def test_the_baselines_keep_their_mode_logic(kind):
    """The hand-over on the wheel's speed is the SMC's: its floor is what holds a rolling car."""
    core, out = _slow_wheel(8.0, 600, f'controller.kind="{kind}"')
    assert core.p.slow_s == 0.0
    assert out.estimate.x1 * core.p.r_w > core.p.min_active_speed_mps and out.mode is EcuMode.ABS_ACTIVE


@pytest.mark.parametrize("value,words", [("-1 m/s", "must be >= 0"), ("2", "missing unit"), ("2 kg", "wrong unit")])
def test_a_bad_hold_speed_is_one_line_naming_the_key(value, words):
    with pytest.raises(ScenarioError) as e:
        ecu_config(apply_overrides(load("dry"), [f'controller.hold_speed="{value}"']))
    msg = str(e.value)
    assert "hold_speed" in msg and words in msg and "\n" not in msg
