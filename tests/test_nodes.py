"""The node I/O shells over python-can's virtual bus, in one process: bad frames, fallback,
the plant without an ECU, and lockstep against the offline sim."""

from __future__ import annotations

import itertools
import threading

import can
import numpy as np
import pytest

import dbc
from ecu.config import ecu_config
from ecu.node import EcuNode
from plant_emulator.config import plant_config
from plant_emulator.node import RECORD_COLUMNS, PlantNode
from scenarios.reader import load
from tools.sim.offline import bus_quantiser, simulate

CODEC = dbc.get_codec()
_channels = itertools.count()


def bus_pair() -> tuple[can.BusABC, can.BusABC]:
    ch = f"test-{next(_channels)}"
    return can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)


def ws_frame(k: int, speed: float = 70.0, demand: float = 1000.0, counter: int | None = None) -> can.Message:
    ctr = k & 0xF if counter is None else counter
    return dbc.to_message(*CODEC.encode(dbc.WheelSpeed(ctr, dbc.SensorStatus.OK, k, speed, demand)))


def ref_frame(k: int, v: float = 25.0) -> can.Message:
    return dbc.to_message(*CODEC.encode(dbc.VehicleSpeedRef(k & 0xF, dbc.RefSensorStatus.OK, k, v)))


def drain(bus: can.BusABC) -> list:
    out = []
    while (m := bus.recv(0.01)) is not None:
        out.append(CODEC.decode(m.arbitration_id, m.data))
    return out


@pytest.fixture
def ecu_and_sniffer():
    ecu_bus, sniff = bus_pair()
    node = EcuNode(ecu_config(load("paper-fig5")), ecu_bus)
    yield node, sniff
    ecu_bus.shutdown()
    sniff.shutdown()


def feed(node: EcuNode, k: int) -> None:
    node.handle(ref_frame(k))
    node.handle(ws_frame(k))


def test_ecu_answers_each_good_wheel_speed_once(ecu_and_sniffer):
    node, sniff = ecu_and_sniffer
    for k in range(25):
        feed(node, k)
    frames = drain(sniff)
    cmds = [f for f in frames if isinstance(f, dbc.BrakeCmd)]
    assert [c.seq for c in cmds] == list(range(25))
    assert [c.counter for c in cmds] == [k & 0xF for k in range(25)]
    assert sum(isinstance(f, dbc.EcuStatus) for f in frames) == 3  # periods 0, 10, 20


def test_ecu_counts_a_period_late_when_its_answer_takes_longer_than_the_period(ecu_and_sniffer):
    node, _ = ecu_and_sniffer
    node._period_us = 0.0  # a deadline no answer can meet: every real-time period is late
    for k in range(5):
        feed(node, k)
    assert (node.handled, node.late_periods) == (5, 5)
    node.lockstep = True  # lockstep has no deadline: nothing is late however slow
    for k in range(5, 10):
        feed(node, k)
    assert (node.handled, node.late_periods) == (10, 5)
    node._period_us = 1e9  # real time again, with a deadline every answer meets
    node.lockstep = False
    for k in range(10, 15):
        feed(node, k)
    assert (node.handled, node.late_periods) == (15, 5)


@pytest.mark.parametrize(
    "bad,reason",
    [
        (lambda k: can.Message(arbitration_id=0x7F0, data=bytes(8), is_extended_id=False), "UNKNOWN_ID"),
        (lambda k: can.Message(arbitration_id=0x0B0, data=bytes(ws_frame(k).data[:5]), is_extended_id=False), "WRONG_DLC"),
        (lambda k: _flip(ws_frame(k)), "BAD_CRC"),
        (lambda k: ws_frame(k, counter=(k - 1) & 0xF), "REPEATED_COUNTER"),
        (lambda k: ws_frame(k, counter=(k + 1) & 0xF), "SKIPPED_COUNTER"),
    ],
    ids=["unknown-id", "wrong-dlc", "bad-crc", "repeated-counter", "skipped-counter"],
)
def test_bad_frames_are_rejected_counted_and_never_answered(ecu_and_sniffer, bad, reason):
    node, sniff = ecu_and_sniffer
    for k in range(5):
        feed(node, k)
    node.handle(bad(5))
    drain(sniff)
    assert node.rejections[reason] == 1
    for k in range(5, 30):
        feed(node, k)
    frames = drain(sniff)
    cmds = [f for f in frames if isinstance(f, dbc.BrakeCmd)]
    assert all(c.seq >= 5 for c in cmds)
    assert len({c.seq for c in cmds}) == len(cmds)  # never two answers to one period
    diag = [f for f in frames if isinstance(f, dbc.EcuDiag)][-1]
    status = [f for f in frames if isinstance(f, dbc.EcuStatus)][-1]
    field = {"UNKNOWN_ID": "rej_unknown_id", "WRONG_DLC": "rej_wrong_dlc", "BAD_CRC": "rej_bad_crc",
             "REPEATED_COUNTER": "rej_repeated_counter", "SKIPPED_COUNTER": "rej_skipped_counter"}[reason]  # fmt: skip
    assert getattr(diag, field) >= 1
    assert status.rejected_frames >= 1


def _flip(msg: can.Message) -> can.Message:
    data = bytearray(msg.data)
    data[4] ^= 0x01
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=False)


def test_missing_wheel_speed_puts_ecu_in_fallback_then_it_recovers():
    ecu_bus, sender = bus_pair()
    cfg = ecu_config(load("paper-fig5"))
    node = EcuNode(cfg, ecu_bus)
    th = threading.Thread(target=node.run, daemon=True)
    th.start()
    try:
        for k in range(20):
            sender.send(ref_frame(k))
            sender.send(ws_frame(k))
        # Silence for 5 timeouts: the ECU must declare it.
        status = _wait_for(sender, lambda f: isinstance(f, dbc.EcuStatus) and f.ecu_mode is dbc.EcuMode.FALLBACK, 1.0)
        assert status.fault_flags & dbc.FaultFlag.WHEEL_SPEED_TIMEOUT
        assert node.timeouts >= 1
        # Frames come back: answered in FALLBACK with the driver's demand, then modulated again.
        modes = []
        for k in range(100, 100 + cfg.recovery_periods + 3):
            sender.send(ref_frame(k))
            sender.send(ws_frame(k, demand=800.0))
            cmd = _wait_for(sender, lambda f: isinstance(f, dbc.BrakeCmd) and f.seq == k, 1.0)
            modes.append((cmd.ecu_mode, cmd.brake_torque_req))
        assert all(m is dbc.EcuMode.FALLBACK and t == pytest.approx(800.0) for m, t in modes[: cfg.recovery_periods - 1])
        assert modes[-1][0] is dbc.EcuMode.ABS_ACTIVE
    finally:
        node.stop_requested = True
        th.join(2)
        ecu_bus.shutdown()
        sender.shutdown()


def _wait_for(bus: can.BusABC, pred, timeout_s: float):
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = bus.recv(0.05)
        if m is None:
            continue
        f = CODEC.decode(m.arbitration_id, m.data)
        if pred(f):
            return f
    raise AssertionError("expected frame did not come")


def test_plant_without_ecu_applies_the_drivers_demand_alone():
    plant_bus, other = bus_pair()
    doc = load("paper-fig5")
    node = PlantNode(plant_config(doc), plant_bus, end_time_s=0.03, stop_speed_mps=0.5, mode="lockstep",
                     cmd_timeout_s=0.002, cmd_loss_limit=3)  # fmt: skip
    c = node.run()
    rows = np.array(node.rows)
    cmd = rows[:, RECORD_COLUMNS.index("brake_torque_cmd_nm")]
    demand = rows[:, RECORD_COLUMNS.index("brake_demand_nm")]
    assert c.lost == c.periods == 30
    assert np.all(cmd[3:] == demand[3:]) and demand[5] == pytest.approx(1000.0)
    plant_bus.shutdown()
    other.shutdown()


def test_plant_rejects_and_counts_bad_brake_commands():
    plant_bus, attacker = bus_pair()
    node = PlantNode(plant_config(load("paper-fig5")), plant_bus, end_time_s=0.01, stop_speed_mps=0.5)
    good = dbc.to_message(*CODEC.encode(dbc.BrakeCmd(0, dbc.EcuMode.ABS_ACTIVE, 0, 500.0, dbc.FaultFlag.NONE)))
    node._handle(_flip(good))
    node._handle(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
    assert node.counters.rejected == 1 and node.counters.rejections == {"BAD_CRC": 1}
    assert node.counters.unknown_ids == 1 and node._pending is None
    node._handle(good)
    assert node._pending is not None and node._pending.brake_torque_req == pytest.approx(500.0)
    plant_bus.shutdown()
    attacker.shutdown()


@pytest.mark.parametrize("name", ["paper-fig5", "paper-fig6", "paper-fig7", "paper-fig8"])
def test_lockstep_over_virtual_bus_equals_offline_sim(name):
    """Both node shells in one thread (tools.sim.lockstep): frames encoded, checked, decoded."""
    from tools.sim.lockstep import run_lockstep

    doc = load(name)
    run = run_lockstep(doc)
    assert run.plant.counters.lost == 0 and run.plant.counters.rejected == 0 and not run.ecu.rejections
    sim = simulate(doc, quantiser=bus_quantiser()).columns
    rows = np.array(run.plant.rows)
    assert len(rows) == len(sim["t_s"])
    for i, col in enumerate(RECORD_COLUMNS):
        if col in sim and col != "omega_w_meas_radps":  # the plant records its value before rounding
            np.testing.assert_allclose(rows[:, i], sim[col], atol=1e-9, rtol=0, err_msg=col)
