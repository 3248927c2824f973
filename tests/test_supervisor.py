"""The ECU's supervisor on its own (``ecu.supervisor``), as the controller is tested: no
frames, no bus, only the events a node tells it and the verdicts it gives."""

from __future__ import annotations

import pytest

import dbc
from ecu.diagnostics import Plausibility, Plausible
from ecu.supervisor import Supervisor, Verdict

T = 1e-3


@pytest.fixture
def sup() -> Supervisor:
    return Supervisor(a_max_radps2=3000.0, period_s=T, timeout_periods=10, recovery_periods=5)


def feed(sup: Supervisor, n: int, *, start: int = 0, y0: float = 80.0, dy: float = -0.05, gap: int = 0,
         braking: bool = True) -> list[Verdict]:  # fmt: skip
    return [sup.wheel_speed((start + k) * T, gap if k == 0 else 0, y0 + dy * k, True, braking) for k in range(n)]


def test_good_samples_are_used_and_raise_nothing(sup):
    assert set(feed(sup, 50)) == {Verdict.USE}
    assert not sup.fallback and sup.fault_flags == dbc.FaultFlag.NONE and sup.memory.as_dict() == {}


def test_one_spike_is_not_used_and_only_remembered(sup):
    feed(sup, 5)
    assert sup.wheel_speed(5 * T, 0, 200.0, True, True) is Verdict.PREDICT
    assert sup.wheel_speed(6 * T, 0, 79.7, True, True) is Verdict.USE  # the reference is still the last good one
    assert not sup.fallback and sup.memory.as_dict()["SENSOR_IMPLAUSIBLE"]["count"] == 1


def test_confirmed_implausible_samples_are_a_sensor_fault_with_fallback(sup):
    feed(sup, 5)
    verdicts = [sup.wheel_speed((5 + k) * T, 0, 200.0, True, True) for k in range(3)]
    assert verdicts == [Verdict.PREDICT] * 3 and sup.fallback
    assert sup.fault_flags & dbc.FaultFlag.SENSOR_FAULT


def test_a_stuck_braked_wheel_is_a_fault_and_a_coasting_one_is_not(sup):
    assert set(feed(sup, 30, dy=0.0, braking=False)) == {Verdict.USE}  # no brake: a constant speed is fine
    verdicts = feed(sup, 30, start=30, dy=0.0, braking=True)
    assert verdicts[:19] == [Verdict.USE] * 19 and set(verdicts[19:]) == {Verdict.PREDICT}
    assert sup.fallback and "SENSOR_STUCK" in sup.memory.as_dict()


def test_a_sequence_gap_as_long_as_the_timeout_is_a_timeout(sup):
    feed(sup, 5)
    assert sup.wheel_speed(20 * T, 14, 79.0, True, True) is Verdict.USE  # 14 periods lost >= 10
    assert sup.fallback and sup.timeouts == 1
    assert sup.memory.as_dict()["LOST_FRAMES"]["count"] == 14
    assert sup.fault_flags & dbc.FaultFlag.WHEEL_SPEED_TIMEOUT


def test_a_short_gap_is_remembered_but_no_fallback(sup):
    feed(sup, 5)
    sup.wheel_speed(9 * T, 3, 79.7, True, True)
    assert not sup.fallback and sup.memory.as_dict()["LOST_FRAMES"]["count"] == 3


def test_recovery_is_debounced_and_clears_the_flags(sup):
    feed(sup, 5)
    assert sup.timeout(6 * T) and not sup.timeout(7 * T)  # one fallback per silence
    verdicts = feed(sup, 5, start=20)
    assert verdicts == [Verdict.USE] * 4 + [Verdict.RECOVERED]
    assert not sup.fallback and sup.fault_flags == dbc.FaultFlag.NONE
    assert sup.memory.as_dict()["WHEEL_SPEED_TIMEOUT"]["count"] == 1  # the fault memory keeps it


def test_a_spike_during_recovery_does_not_count_as_good(sup):
    feed(sup, 5)
    sup.timeout(6 * T)
    feed(sup, 3, start=20)
    assert sup.wheel_speed(23 * T, 0, 300.0, True, True) is Verdict.PREDICT
    assert feed(sup, 2, start=24, y0=79.8) == [Verdict.USE, Verdict.RECOVERED]


def test_sensor_dropout_falls_back_and_resets_plausibility(sup):
    feed(sup, 5)
    assert sup.wheel_speed(5 * T, 0, 0.0, False, True) is Verdict.USE  # the core sees sensor_ok False
    assert sup.fallback and sup.fault_flags & dbc.FaultFlag.SENSOR_DROPOUT
    assert sup.wheel_speed(6 * T, 0, 10.0, True, True) is Verdict.USE  # a new level, no spike: reset


def test_rejections_and_late_periods_raise_their_flags(sup):
    sup.rejected(dbc.Rejection.BAD_CRC, 0.0)
    sup.rejected(dbc.Rejection.UNKNOWN_ID, 0.0)
    assert sup.fault_flags == dbc.FaultFlag.BAD_CRC
    sup.late(0.001)
    assert sup.fault_flags & dbc.FaultFlag.DEADLINE_MISS and sup.late_periods == 1
    assert set(sup.memory.as_dict()) == {"BAD_CRC", "UNKNOWN_ID", "DEADLINE_MISS"}


def test_plausibility_gives_enum_verdicts():
    p = Plausibility(3000.0, T)
    assert p.check(80.0, 1, True) is Plausible.OK
    assert p.check(120.0, 1, True) is Plausible.SPIKE
    assert p.check(82.0, 1, True) is Plausible.OK  # within 3000 * 1e-3 + 1 of the last accepted
