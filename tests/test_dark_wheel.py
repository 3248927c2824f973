"""A tone wheel that stops gives no edges: the plant reports that as sensor status DROPOUT.

While the ABS brakes a car that moves, a wheel that had fallen below half the car's speed
and then goes dark is a locked wheel, not a failed sensor (``EcuCore.reads_dark_as_locked``):
the ECU reads speed 0 and releases, for up to ``[ecu] dark_wheel_time``. Before, it fell
back to the driver's demand at once, which holds a locked wheel locked, so the edges never
came back: in the 2,000-draw envelope sweep (48-tooth wheel) 512 of the SMC's stops locked
above 15 km/h for longer than the 0.1 s tolerance, up to 14.9 s, and some did not stop.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import dbc
from ecu.config import ecu_config
from ecu.core import EcuInput, EcuMode, EcuState
from ecu.supervisor import Supervisor, Verdict
from scenarios.overrides import apply_overrides, load_with
from scenarios.reader import ScenarioError, load
from tools.analysis import metrics
from tools.sim.lockstep import run_lockstep
from tools.sim.offline import bus_quantiser, simulate
from tools.sweep.runs import expand
from tools.sweep.spec import load_spec

SPEC = Path(__file__).resolve().parents[1] / "tools" / "sweep" / "envelope.toml"
DEMAND = 2500.0


def _core(*sets: str):
    return ecu_config(load_with("dry", ['observer.feedback="sliding"', "sensor.teeth=48", *sets])).core


def _braked_to(core, ratio: float, periods: int = 300):
    """The core's state after braking with the wheel falling to ``ratio`` of the initial speed
    (the car barely slows in 0.3 s): a wheel locking (ratio small) or rolling (near 1)."""
    y0 = 80.0
    st = core.initial(y0, y0)
    for k in range(periods):
        y = y0 * (1.0 - (1.0 - ratio) * min(1.0, k / (0.8 * periods)))
        st, _ = core.step(st, EcuInput(y, True, DEMAND))
    return st


def test_a_locking_wheel_that_goes_dark_is_released_then_falls_back_if_it_stays_dark():
    core = _core()
    st = _braked_to(core, 0.2)
    assert core.reads_dark_as_locked(st)
    n_dark = int(round(core.p.dark_s / core.p.period_s))
    for _ in range(n_dark):
        st, out = core.step(st, EcuInput(0.0, False, DEMAND))
        assert out.mode is EcuMode.ABS_ACTIVE and out.brake_torque_nm == 0.0  # released, not the demand
    st, out = core.step(st, EcuInput(0.0, False, DEMAND))  # dark beyond dark_wheel_time: a failed sensor
    assert out.mode is EcuMode.FALLBACK and out.brake_torque_nm == DEMAND
    st, out = core.step(st, EcuInput(0.0, False, DEMAND))
    assert out.mode is EcuMode.FALLBACK  # no second grace while it stays dark


def test_a_wheel_that_goes_dark_just_after_the_ecus_own_release_is_locked_too():
    # Sweep draw 1876 (lambda_p 0.06, jump to 0.2): the SMC released (request 0), the wheel
    # went dark the next period and was taken for a drop-out: 2,500 N m for one period
    # locked it, and the dark window ran out before it turned a tooth again.
    core = _core()
    st = _braked_to(core, 0.2)
    released = EcuState(st.k, st.controller, st.observer, 0.0, st.estimate, 0)
    assert core.reads_dark_as_locked(released)
    _, out = core.step(released, EcuInput(0.0, False, DEMAND))
    assert out.mode is EcuMode.ABS_ACTIVE and out.brake_torque_nm == 0.0


# Envelope sweep draws (lambda_p 0.06, jump to 0.2 at 1 s, 48 teeth) whose wheel, released
# from a lock at 2.5 m/s with 2 % of adhesion at full slip, turned less than a tooth in
# 100 ms: the ECU fell back, the driver's demand held it locked at 0.024 g, and the car
# did not stop within 15 s. 866: 2 ms period, 16 ms lag; 224: 1 ms period, 12 ms lag.
# Compared without the SMC's torque hold below 2.5 m/s, which saves both with 100 ms too
# (tests/test_low_speed.py): the window is what is tested here.
@pytest.mark.parametrize("run_id", [866, 224])
def test_a_slow_spin_up_out_of_a_lock_gets_the_200_ms_window_and_the_car_stops(run_id):
    doc, seed = _draw(run_id)
    assert simulate(doc, quantiser=bus_quantiser(), seed=seed).stopped
    no_hold = _with(doc, 'controller.hold_speed="0 m/s"')
    assert simulate(no_hold, quantiser=bus_quantiser(), seed=seed).stopped
    assert not simulate(_with(no_hold, 'ecu.dark_wheel_time="0.1 s"'), quantiser=bus_quantiser(), seed=seed).stopped


def test_a_wheel_that_goes_dark_with_the_car_below_the_hand_over_speed_is_no_drop_out():
    """Below min_active_speed (1 m/s) a 48-tooth wheel gives an edge every 40 ms or more:
    dark there is a stopping wheel. On the bus, envelope draw 127 flagged SENSOR_DROPOUT at
    0.56 m/s, 50 ms before the car stopped (below: the supervisor's test)."""
    core = _core()
    slow = 0.9 * core.p.min_active_speed_mps / core.p.r_w
    st = core.initial(slow, slow)
    for _ in range(5):
        st, out = core.step(st, EcuInput(slow, True, DEMAND))
    assert out.mode is EcuMode.PASSIVE and core.reads_dark_as_locked(st)
    st, out = core.step(st, EcuInput(0.0, False, DEMAND))
    assert out.mode is EcuMode.PASSIVE and out.brake_torque_nm == DEMAND  # the driver's, not a fallback


@pytest.mark.parametrize("sets", [(), ('controller.kind="off"',), ('ecu.dark_wheel_time="0 s"',)])
def test_a_rolling_wheel_that_goes_dark_or_an_ecu_without_the_grace_falls_back_at_once(sets):
    core = _core(*sets)
    st = _braked_to(core, 0.9 if not sets else 0.2)  # rolling at 90 %: a sensor that failed
    assert not core.reads_dark_as_locked(st)
    _, out = core.step(st, EcuInput(0.0, False, DEMAND))
    assert out.mode is EcuMode.FALLBACK and out.brake_torque_nm == DEMAND


def test_the_supervisor_takes_a_locked_dark_wheel_as_no_dropout():
    sup = Supervisor(a_max_radps2=3000.0, period_s=1e-3, timeout_periods=10, recovery_periods=5)
    for k in range(5):
        sup.wheel_speed(k * 1e-3, 0, 80.0, True, True)
    assert sup.wheel_speed(5e-3, 0, 0.0, False, True, locked=True) is Verdict.USE
    assert not sup.fallback and sup.fault_flags == dbc.FaultFlag.NONE and sup.memory.as_dict() == {}
    sup.wheel_speed(6e-3, 0, 0.0, False, True, locked=False)  # dark too long: the drop-out
    assert sup.fallback and sup.fault_flags & dbc.FaultFlag.SENSOR_DROPOUT


@pytest.mark.parametrize("value,words", [("2 s", "must be <= 1"), ("-1 ms", "must be >= 0"), ("100", "missing unit"),
                                         ("100 kg", "wrong unit")])  # fmt: skip
def test_a_bad_dark_wheel_time_is_one_line_naming_the_key(value, words):
    with pytest.raises(ScenarioError) as e:
        ecu_config(apply_overrides(load("dry"), [f'ecu.dark_wheel_time="{value}"']))
    msg = str(e.value)
    assert "dark_wheel_time" in msg and words in msg and "\n" not in msg


def _draw(run_id: int):
    spec = load_spec(SPEC)
    run = next(r for r in expand(spec) if r.controller == "smc" and r.run_id == run_id)
    return run.document(spec.base), run.noise_seed


def _with(doc, *sets: str):
    return apply_overrides(doc, list(sets))


# Envelope sweep draws that locked the wheel above 15 km/h for seconds before (lock [s], stopped):
# 127 paper 0.06 -> 0.9 at 1 s, 10 ms period, 19 ms lag + 4.5 ms dead time (14.9, no);
# 28 dry -> 0.2 at 1 s, 10 ms period, 12 ms + 3.9 ms (7.7, yes).
@pytest.mark.parametrize("run_id", [127, 28])
def test_envelope_draws_that_locked_for_seconds_now_stop_within_the_lock_tolerance(run_id):
    doc, seed = _draw(run_id)
    run = simulate(doc, quantiser=bus_quantiser(), seed=seed)
    assert run.stopped and metrics.max_lock_s(run.columns) <= metrics.LOCK_TOLERANCE_S
    # Without the grace the fallback holds the wheel locked: the test can fail.
    old = simulate(_with(doc, 'ecu.dark_wheel_time="0 s"'), quantiser=bus_quantiser(), seed=seed)
    assert metrics.max_lock_s(old.columns) > 1.0


def test_on_the_bus_the_supervisor_does_not_fall_back_on_a_locked_dark_wheel():
    doc, seed = _draw(127)
    r = run_lockstep(doc, seed=seed)
    c = r.trace()
    mode, v = np.asarray(c["mode"]), np.asarray(c["v_mps"])
    assert not np.any((mode == int(EcuMode.FALLBACK)) & (v > metrics.LOCK_MIN_SPEED_MPS))
    assert metrics.max_lock_s(c) <= metrics.LOCK_TOLERANCE_S and "SENSOR_DROPOUT" not in r.fault_memory


def test_a_stall_at_the_torque_floor_starts_a_probe_after_some_progress():
    """Draw 362 (dry -> 0.2 at 1 s, r_w -7 %, 0.36 rad/s noise, 5 ms, 13 ms lag): the speed
    estimate 17 % high read a free-rolling wheel as slip -0.15, the slip came back from -0.21
    to about -0.08 and stalled, and the torque floor held for 12 s (not stopped): the stall
    test compared with the slip where the floor began, now per floor_probe_s window."""
    doc, seed = _draw(362)
    run = simulate(doc, quantiser=bus_quantiser(), seed=seed)
    assert run.stopped


def test_a_single_sample_after_a_rise_is_no_plateau():
    """At a 10 ms period flat_s (6 ms) is under one period: a plateau needs two samples, so
    a sample of a wheel still spinning up does not anchor x1 (with one, the first sample of
    a wheel spinning up out of the dark anchored x1 at 0.9 rad/s for a car at 2.3 m/s in
    sweep draw 1, and taught kappa its error)."""
    core = _core('run.period="10 ms"', 'observer.lag_search="0 ms"')  # the reference speed alone
    obs = core.observer
    st = obs.initial(80.0, 80.0)
    for k in range(40):
        st, _ = obs.step(st, 76.0 - 0.8 * k, -900.0)  # braking at about 0.8 g, the wheel below the car
    x1 = st.x1
    y = x1 - 20.0
    while y < x1 - 1.0:  # released: the wheel spins up 3 rad/s per period, from well below the car
        st, _ = obs.step(st, y, 0.0)
        assert not st.anchored and st.x1 >= 0.95 * x1
        y += 3.0
    for _ in range(4):  # at the car's speed: a plateau
        st, _ = obs.step(st, x1 - 0.5, 0.0)
    assert st.anchored and st.x1 == pytest.approx(x1 - 0.5, abs=0.2)
