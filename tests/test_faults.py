"""Faults: each row of the README's fault table, run in lockstep in one process (both node
shells, deterministic), plus process-level faults through ``abs-bench run``."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from scenarios.faults import parse_fault
from scenarios.reader import ScenarioError, load
from tools.rig.fault_memory import longest_lock_s, recovery_periods
from tools.sim.lockstep import run_lockstep

pytestmark = pytest.mark.faults
T = 1e-3
KEEPS_CONTROL_LOCK_LIMIT_S = 0.02  # faults that leave the ECU in control: no wheel lock over 20 ms


def run(spec: str, scenario: str = "paper-fig5"):
    r = run_lockstep(load(scenario), faults=(parse_fault(spec),))
    return r, r.trace()


def first_s(r, name: str) -> float:
    assert name in r.fault_memory, r.fault_memory
    return r.fault_memory[name]["first_s"]


def test_no_fault_no_memory_and_no_lock():
    r, c = run("error_frames@9s")  # a fault after the stop: a clean run
    assert r.fault_memory == {} and longest_lock_s(c, T)[0] == 0.0


def test_single_dropped_frame_is_held_over_and_control_continues():
    r, c = run("drop@1s")
    assert abs(first_s(r, "LOST_FRAMES") - 1.0) <= 3 * T
    assert r.plant.counters.fallback_periods == 0  # the plant held the last request
    assert longest_lock_s(c, T)[0] <= KEEPS_CONTROL_LOCK_LIMIT_S
    assert recovery_periods(c, 1.001, T)[0] <= 2


def test_corrupted_frame_bad_crc_rejected_not_answered():
    r, c = run("corrupt@1s")
    assert r.fault_memory["BAD_CRC"]["count"] == 1 and abs(first_s(r, "BAD_CRC") - 1.0) <= 2 * T
    i = int(round(1.0 / T))
    assert np.isnan(c["mode"][i])  # the corrupted period got no answer
    assert recovery_periods(c, 1.001, T)[0] <= 2
    assert longest_lock_s(c, T)[0] <= KEEPS_CONTROL_LOCK_LIMIT_S


def test_duplicated_frames_are_dropped_as_replays():
    r, c = run("duplicate@1s+20ms")
    assert r.fault_memory["STALE_FRESHNESS"]["count"] == 20  # SecOC's freshness sees a duplicate before E2E
    assert r.plant.counters.lost == 0  # every period still answered once
    assert longest_lock_s(c, T)[0] <= KEEPS_CONTROL_LOCK_LIMIT_S


def test_reordered_frames_are_rejected_as_skipped_and_resynchronised():
    r, c = run("reorder@1s")
    assert "SKIPPED_COUNTER" in r.fault_memory
    assert recovery_periods(c, 1.001, T)[0] <= 3
    assert longest_lock_s(c, T)[0] <= KEEPS_CONTROL_LOCK_LIMIT_S


def test_delayed_frames_are_rejected_and_control_holds():
    r, c = run("delay@1s+5ms:3")
    assert "SKIPPED_COUNTER" in r.fault_memory and "LOST_FRAMES" in r.fault_memory
    assert recovery_periods(c, 1.005, T)[0] <= 5
    assert longest_lock_s(c, T)[0] <= KEEPS_CONTROL_LOCK_LIMIT_S


def test_frozen_alive_counter_puts_the_ecu_in_fallback_then_it_recovers():
    r, c = run("freeze_counter@1s+30ms")
    assert abs(first_s(r, "REPEATED_COUNTER") - 1.0) <= 2 * T
    assert "WHEEL_SPEED_TIMEOUT" in r.fault_memory  # no usable frame for 10 periods
    answered, resync = recovery_periods(c, 1.03, T)
    assert answered <= 3 and resync <= 6  # 5 good frames of debounce, then modulating


def test_stuck_wheel_speed_is_detected_within_20_periods():
    r, c = run("stuck_value@1s+200ms")
    assert 1.0 < first_s(r, "SENSOR_STUCK") <= 1.0 + 21 * T
    during = (c["t_s"] >= 1.0 + 21 * T) & (c["t_s"] < 1.2)
    assert np.all(c["mode"][during] == 2)  # FALLBACK for as long as the value is stuck
    assert recovery_periods(c, 1.2, T)[1] is not None


def test_wheel_speed_spike_is_not_used_and_control_continues():
    r, c = run("spike@1s:30")
    assert r.fault_memory["SENSOR_IMPLAUSIBLE"]["count"] == 1
    i = int(round(1.0 / T))
    assert c["mode"][i] == 1  # still modulating, on the observer's prediction
    assert abs(c["slip"][i + 1] - (-0.12)) < 0.01
    assert longest_lock_s(c, T)[0] <= KEEPS_CONTROL_LOCK_LIMIT_S


def test_sensor_dropout_gives_fallback_at_once_and_debounced_recovery():
    r, c = run("dropout@1s+100ms")
    assert abs(first_s(r, "SENSOR_DROPOUT") - 1.0) <= T
    window = (c["t_s"] >= 1.0) & (c["t_s"] < 1.1)
    assert np.all(c["mode"][window] == 2)
    answered, resync = recovery_periods(c, 1.1, T)
    assert answered == 0 and resync == 4  # the 5th good frame in a row is modulated again


def test_bus_silence_is_a_timeout_then_conventional_braking_then_recovery():
    r, c = run("silence@1s+100ms")
    assert "WHEEL_SPEED_TIMEOUT" in r.fault_memory
    assert r.plant.counters.fallback_periods >= 95  # the driver's demand alone
    answered, resync = recovery_periods(c, 1.1, T)
    assert answered <= 2 and resync <= 6


def test_error_frames_are_ignored_and_counted():
    r, c = run("error_frames@1s+50ms")
    assert r.fault_memory["ERROR_FRAME"]["count"] == 50
    assert r.plant.counters.lost == 0 and longest_lock_s(c, T)[0] == 0.0


def test_frame_drop_rate_keeps_the_wheel_from_locking():
    r, c = run("drop@0.5s+1s:0.2")
    assert r.fault_memory["LOST_FRAMES"]["count"] > 100
    assert longest_lock_s(c, T)[0] <= KEEPS_CONTROL_LOCK_LIMIT_S
    assert r.plant.stopped


def test_ecu_killed_and_restarted_resynchronises_at_once():
    r, c = run("ecu_kill@1s+200ms")
    assert r.ecu_restarts == 1
    assert r.plant.counters.fallback_periods >= 190  # the driver's demand while the ECU was gone
    answered, resync = recovery_periods(c, 1.2, T)
    assert answered == 0 and resync <= 1


def test_plant_killed_ends_the_run_with_what_was_recorded():
    r, c = run("plant_kill@1s")
    assert r.periods == 1000 and len(c["t_s"]) == 1000


@pytest.mark.parametrize("bad", ["drop@1s+5ms:7", "nosuch@1s", "drop@1+5ms", "delay@1s:0.5", "drop"])
def test_bad_fault_spec_is_one_line(bad):
    with pytest.raises(ScenarioError) as e:
        parse_fault(bad)
    assert "\n" not in str(e.value) and "--fault" in str(e.value)


@pytest.mark.slow
def test_run_with_faults_names_them_and_keeps_the_fault_memory_over_an_ecu_restart(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "tools.cli", "run", "--scenario", "paper-fig5", "--mode", "lockstep",
                        "--interface", "remote", "--fault", "corrupt@0.5s", "--fault", "ecu_kill@1s+100ms",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert [f["kind"] for f in s["faults"]] == ["corrupt", "ecu_kill"]
    assert "BAD_CRC" in s["fault_memory"]  # written by the first ECU before it was killed
    assert s["faults"][1]["resync_periods"] <= 1
    assert s["node_status"]["abs-plant"] == 0
    import can

    frames = list(can.LogReader(str(out / "capture.log")))  # readable after the kill
    assert len(frames) > 5000
