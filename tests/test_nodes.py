"""The sans-I/O nodes (``ecu.bus_node``, ``plant_emulator.bus_node``) fed frames directly:
bad frames, fallback, late periods, the plant without an ECU, lockstep against the offline
sim; and their I/O shells over python-can's virtual bus."""

from __future__ import annotations

import itertools
import threading

import can
import numpy as np
import pytest

import dbc
from dbc import CanFrame
from dbc.record import names
from ecu.bus_node import EcuNode
from ecu.config import ecu_config
from ecu.shell import EcuShell
from plant_emulator import record as plant_record
from plant_emulator.bus_node import PlantNode
from plant_emulator.config import plant_config
from plant_emulator.shell import PlantShell
from scenarios.reader import load
from tools.sim.offline import bus_quantiser, simulate

CODEC = dbc.get_codec()
PLANT_COLUMNS = names(plant_record.COLUMNS)
WS_ID = dbc.frame_id(dbc.WheelSpeed)
_channels = itertools.count()


def bus_pair() -> tuple[can.BusABC, can.BusABC]:
    ch = f"test-{next(_channels)}"
    return can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)


def ws_frame(k: int, speed: float = 70.0, demand: float = 1000.0, counter: int | None = None) -> CanFrame:
    ctr = k & 0xF if counter is None else counter
    return CanFrame(*CODEC.encode(dbc.WheelSpeed(ctr, dbc.SensorStatus.OK, k, speed, demand)))


def ref_frame(k: int, v: float = 25.0) -> CanFrame:
    return CanFrame(*CODEC.encode(dbc.VehicleSpeedRef(k & 0xF, dbc.RefSensorStatus.OK, k, v)))


class Ecu:
    """An ECU node fed by hand, its answers decoded; ``took_s`` is each period's handling time."""

    def __init__(self, scenario: str = "paper-fig5") -> None:
        self.node = EcuNode(ecu_config(load(scenario)))
        self.sent: list = []
        self.took_s = 0.0

    def frame(self, f: CanFrame, now_s: float = 0.0) -> None:
        r = self.node.receive(f, now_s)
        self.sent += [CODEC.decode(g.arbitration_id, g.data) for g in r.frames]
        if r.row is not None:
            self.node.answered(now_s + self.took_s)

    def period(self, k: int, **ws) -> None:
        self.frame(ref_frame(k), k * 1e-3)
        self.frame(ws_frame(k, **ws), k * 1e-3)

    def drain(self) -> list:
        out, self.sent = self.sent, []
        return out


@pytest.fixture
def ecu() -> Ecu:
    return Ecu()


def test_ecu_answers_each_good_wheel_speed_once(ecu):
    for k in range(25):
        ecu.period(k)
    frames = ecu.drain()
    cmds = [f for f in frames if isinstance(f, dbc.BrakeCmd)]
    assert [c.seq for c in cmds] == list(range(25))
    assert [c.counter for c in cmds] == [k & 0xF for k in range(25)]
    assert sum(isinstance(f, dbc.EcuStatus) for f in frames) == 3  # periods 0, 10, 20


def test_ecu_counts_a_period_late_when_its_answer_takes_longer_than_the_period(ecu):
    ecu.took_s = 2e-3  # an answer 2 ms after its WheelSpeed, at a 1 ms period: late
    for k in range(5):
        ecu.period(k)
    assert (ecu.node.handled, ecu.node.late_periods) == (5, 5)
    ecu.node.lockstep = True  # lockstep has no deadline: nothing is late however slow
    for k in range(5, 10):
        ecu.period(k)
    assert (ecu.node.handled, ecu.node.late_periods) == (10, 5)
    ecu.took_s = 0.5e-3  # real time again, every answer within its period
    ecu.node.lockstep = False
    for k in range(10, 15):
        ecu.period(k)
    assert (ecu.node.handled, ecu.node.late_periods) == (15, 5)


def test_late_periods_reach_the_bus_in_ecu_diag_and_raise_deadline_miss(ecu):
    """EcuDiag.LatePeriods carries the ECU's count, and a late period sets DEADLINE_MISS in
    the BrakeCmds that follow and in EcuStatus (both were never sent before)."""
    for k in range(10):
        ecu.period(k)
    on_time = ecu.drain()
    assert [f.late_periods for f in on_time if isinstance(f, dbc.EcuDiag)] == [0]
    assert not any(f.ecu_fault_flags & dbc.FaultFlag.DEADLINE_MISS for f in on_time if isinstance(f, dbc.BrakeCmd))
    ecu.took_s = 3e-3
    for k in range(10, 17):
        ecu.period(k)
    ecu.took_s = 0.0
    for k in range(17, 21):
        ecu.period(k)
    frames = ecu.drain()
    # Period 10's EcuDiag goes out with its answer, before that answer is known to be late.
    assert [f.late_periods for f in frames if isinstance(f, dbc.EcuDiag)] == [0, 7]  # periods 10 and 20
    cmds = {f.seq: f for f in frames if isinstance(f, dbc.BrakeCmd)}
    assert not cmds[10].ecu_fault_flags & dbc.FaultFlag.DEADLINE_MISS  # known only once its answer is out
    assert all(cmds[k].ecu_fault_flags & dbc.FaultFlag.DEADLINE_MISS for k in range(11, 21))
    status = [f for f in frames if isinstance(f, dbc.EcuStatus)][-1]
    assert status.fault_flags & dbc.FaultFlag.DEADLINE_MISS
    assert ecu.node.memory.as_dict()["DEADLINE_MISS"]["count"] == 7


@pytest.mark.parametrize(
    "bad,reason",
    [
        (lambda k: CanFrame(0x7F0, bytes(8)), "UNKNOWN_ID"),
        (lambda k: CanFrame(WS_ID, bytes(ws_frame(k).data[:5])), "WRONG_DLC"),
        (lambda k: _flip(ws_frame(k)), "BAD_CRC"),
        (lambda k: ws_frame(k, counter=(k - 1) & 0xF), "REPEATED_COUNTER"),
        (lambda k: ws_frame(k, counter=(k + 1) & 0xF), "SKIPPED_COUNTER"),
    ],
    ids=["unknown-id", "wrong-dlc", "bad-crc", "repeated-counter", "skipped-counter"],
)
def test_bad_frames_are_rejected_counted_and_never_answered(ecu, bad, reason):
    for k in range(5):
        ecu.period(k)
    ecu.frame(bad(5))
    ecu.drain()
    assert ecu.node.rejections[reason] == 1
    for k in range(5, 30):
        ecu.period(k)
    frames = ecu.drain()
    cmds = [f for f in frames if isinstance(f, dbc.BrakeCmd)]
    assert all(c.seq >= 5 for c in cmds)
    assert len({c.seq for c in cmds}) == len(cmds)  # never two answers to one period
    diag = [f for f in frames if isinstance(f, dbc.EcuDiag)][-1]
    status = [f for f in frames if isinstance(f, dbc.EcuStatus)][-1]
    field = {"UNKNOWN_ID": "rej_unknown_id", "WRONG_DLC": "rej_wrong_dlc", "BAD_CRC": "rej_bad_crc",
             "REPEATED_COUNTER": "rej_repeated_counter", "SKIPPED_COUNTER": "rej_skipped_counter"}[reason]  # fmt: skip
    assert getattr(diag, field) >= 1
    assert status.rejected_frames >= 1


def test_a_timeout_puts_the_ecu_in_fallback_then_good_frames_end_it(ecu):
    cfg = ecu.node.cfg
    for k in range(20):
        ecu.period(k)
    ecu.drain()
    frames = [CODEC.decode(f.arbitration_id, f.data) for f in ecu.node.timeout(0.03)]
    status = [f for f in frames if isinstance(f, dbc.EcuStatus)][0]
    assert status.ecu_mode is dbc.EcuMode.FALLBACK and status.fault_flags & dbc.FaultFlag.WHEEL_SPEED_TIMEOUT
    assert ecu.node.timeout(0.04) == [] and ecu.node.timeouts == 1  # one timeout per silence
    modes = []
    for k in range(100, 100 + cfg.recovery_periods + 3):
        ecu.period(k, demand=800.0)
        cmd = [f for f in ecu.drain() if isinstance(f, dbc.BrakeCmd)][0]
        modes.append((cmd.ecu_mode, cmd.brake_torque_req))
    assert all(m is dbc.EcuMode.FALLBACK and t == pytest.approx(800.0) for m, t in modes[: cfg.recovery_periods - 1])
    assert modes[-1][0] is dbc.EcuMode.ABS_ACTIVE


def test_the_ecu_shell_declares_a_timeout_from_the_wall_clock_then_recovers():
    """The same over python-can's virtual bus: the shell's receive timeout is the node's."""
    ecu_bus, sender = bus_pair()
    cfg = ecu_config(load("paper-fig5"))
    node = EcuNode(cfg)
    shell = EcuShell(node, ecu_bus)
    th = threading.Thread(target=shell.run, daemon=True)
    th.start()
    try:
        for k in range(20):
            sender.send(dbc.message_of(ref_frame(k)))
            sender.send(dbc.message_of(ws_frame(k)))
        status = _wait_for(sender, lambda f: isinstance(f, dbc.EcuStatus) and f.ecu_mode is dbc.EcuMode.FALLBACK, 1.0)
        assert status.fault_flags & dbc.FaultFlag.WHEEL_SPEED_TIMEOUT
        assert node.timeouts >= 1
        modes = []
        for k in range(100, 100 + cfg.recovery_periods + 3):
            sender.send(dbc.message_of(ref_frame(k)))
            sender.send(dbc.message_of(ws_frame(k, demand=800.0)))
            cmd = _wait_for(sender, lambda f: isinstance(f, dbc.BrakeCmd) and f.seq == k, 1.0)
            modes.append((cmd.ecu_mode, cmd.brake_torque_req))
        assert all(m is dbc.EcuMode.FALLBACK and t == pytest.approx(800.0) for m, t in modes[: cfg.recovery_periods - 1])
        assert modes[-1][0] is dbc.EcuMode.ABS_ACTIVE
        # queued frames are taken together and only the newest WheelSpeed is answered
        assert len(shell.rows) == node.handled and node.handled + node.stale_dropped == 20 + len(modes)
    finally:
        node.stop_requested = True
        th.join(2)
        ecu_bus.shutdown()
        sender.shutdown()


def _flip(f: CanFrame) -> CanFrame:
    data = bytearray(f.data)
    data[4] ^= 0x01
    return CanFrame(f.arbitration_id, bytes(data))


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
    node = PlantNode(plant_config(doc), end_time_s=0.03, stop_speed_mps=0.5, lockstep=True, cmd_loss_limit=3)
    shell = PlantShell(node, plant_bus, cmd_timeout_s=0.002)
    c = shell.run(realtime=False)
    rows = np.array(shell.rows)
    cmd = rows[:, PLANT_COLUMNS.index("brake_torque_cmd_nm")]
    demand = rows[:, PLANT_COLUMNS.index("brake_demand_nm")]
    assert c.lost == c.periods == 30
    assert np.all(cmd[3:] == demand[3:]) and demand[5] == pytest.approx(1000.0)
    plant_bus.shutdown()
    other.shutdown()


def test_plant_rejects_and_counts_bad_brake_commands():
    node = PlantNode(plant_config(load("paper-fig5")), end_time_s=0.01, stop_speed_mps=0.5)
    good = CanFrame(*CODEC.encode(dbc.BrakeCmd(0, dbc.EcuMode.ABS_ACTIVE, 0, 500.0, dbc.FaultFlag.NONE)))
    node.receive(_flip(good))
    node.receive(CanFrame(0x123, b"\x01"))
    assert node.counters.rejected == 1 and node.counters.rejections == {"BAD_CRC": 1}
    assert node.counters.unknown_ids == 1 and node.pending is None
    node.receive(good)
    assert node.answer(0) is not None and node.answer(0).brake_torque_req == pytest.approx(500.0)
    assert node.answer(1) is None


@pytest.mark.parametrize("name", ["paper-fig5", "paper-fig6", "paper-fig7", "paper-fig8"])
def test_lockstep_of_the_nodes_in_one_thread_equals_offline_sim(name):
    """Both nodes in one thread (tools.sim.lockstep): frames encoded, checked, decoded."""
    from tools.sim.lockstep import run_lockstep

    doc = load(name)
    run = run_lockstep(doc)
    assert run.plant.counters.lost == 0 and run.plant.counters.rejected == 0 and not run.ecu.rejections
    sim = simulate(doc, quantiser=bus_quantiser()).columns
    trace = run.trace()
    assert len(trace["t_s"]) == len(sim["t_s"]) and set(trace) == set(sim)
    for col, values in trace.items():
        np.testing.assert_allclose(values, sim[col], atol=1e-9, rtol=0, err_msg=col)


@pytest.mark.parametrize("main, argv, status", [
    ("ecu.node", ["--max-idle", "0.05"], 0),
    ("plant_emulator.node", ["--wait-start", "--start-timeout", "0.05"], 3),
])  # fmt: skip
def test_a_node_freezes_its_start_up_heap_before_its_loop(main, argv, status, monkeypatch, tmp_path):
    """Both nodes' processes keep the objects of their start-up (imports, DBC, configuration)
    out of the collector's walks (``dbc.settle_heap``), so that no full collection of them
    stalls the loop; the loop's own objects are still collected."""
    import gc
    import importlib

    frozen: list[int] = []
    real = dbc.settle_heap

    def settle() -> None:
        real()
        frozen.append(gc.get_freeze_count())

    monkeypatch.setattr(dbc, "settle_heap", settle)
    try:
        ch = f"test-{next(_channels)}"
        dbc.keygen(tmp_path / "bench.key")
        args = ["--scenario", "dry", "--interface", "virtual", "--channel", ch, "--key-file", str(tmp_path / "bench.key"),
                *argv]  # fmt: skip
        assert importlib.import_module(main).main(args) == status
        assert frozen and frozen[0] > 10_000 and gc.isenabled()
    finally:
        gc.unfreeze()


# A signal that lands while the compiled (mypyc) ECU loop computes, not blocked in a poll:
# CPython runs its Python handler only from the interpreter's loop, which compiled code
# never enters (an ECU in the guest once ignored the bench's Ctrl-C for 120 s; before the
# fix this child ran on until killed). The child runs the ECU's shell over the raw-socket
# path (``FrameIO`` on a socketpair, a thread draining the far end) and trips SIGINT from a
# thread with ``_thread.interrupt_main``, which sets the signal's flag as CPython's C
# handler does but interrupts no poll: what a signal that lands between two polls leaves
# behind. In a child process, since a loop that ignores it runs on for good.
_SIGNAL_CHILD = """
import _thread, signal, socket, threading, time
import can
from dbc import FrameIO
from ecu.bus_node import EcuNode
from ecu.config import ecu_config
from ecu.shell import EcuShell
from scenarios.reader import load

def drain(sock):
    while True:
        sock.recv(100)

node = EcuNode(ecu_config(load("paper-fig5")))
bus = can.Bus(interface="virtual", channel="signal")
shell = EcuShell(node, bus)
near, far = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
shell.io = FrameIO(bus, sock=near)
threading.Thread(target=drain, args=(far,), daemon=True).start()
signal.signal(signal.SIGINT, lambda signum, frame: setattr(node, "stop_requested", True))
threading.Timer(0.1, _thread.interrupt_main, (signal.SIGINT,)).start()
t0 = time.monotonic()
shell.run()
print(f"{time.monotonic() - t0:.3f}")
"""


def test_a_signal_that_lands_while_the_compiled_ecu_loop_computes_still_stops_it():
    import subprocess
    import sys

    try:
        out = subprocess.run([sys.executable, "-c", _SIGNAL_CHILD], capture_output=True, text=True, timeout=20.0,
                             check=True)  # fmt: skip
    except subprocess.TimeoutExpired:
        pytest.fail("the ECU's loop ignored a signal that came while it computed (killed after 20 s)")
    assert float(out.stdout.split()[-1]) < 2.0
