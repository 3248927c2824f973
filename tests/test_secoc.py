"""SecOC (dbc/secoc.py), its place in the receive path, and a third node on the bus.

A third node sends forged BrakeCmd, WheelSpeed and BenchControl frames (valid E2E, no
key), replays a capture of an earlier run, and sends random cangen-like traffic: none is
acted on, each is counted under its own rejection kind, the stop is the unattacked one,
and the intrusion report names the identifiers.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest
from cantools.autosar.secoc import apply_authenticator

import dbc
from dbc import CanFrame, Rejected, Rejection, SecOC
from dbc.bench_rules import BenchVerdict, NodeState, bench_verdict
from dbc.codec import Codec
from dbc.database import load_database
from dbc.layout import LayoutError
from dbc.secoc import MAX_AGE_S, cantools_message, secoc_layout
from ecu.bus_node import EcuNode
from ecu.config import ecu_config
from scenarios.reader import load
from tools.sim.lockstep import run_lockstep

CODEC = dbc.get_codec()
WS = dbc.frame_id(dbc.WheelSpeed)
CMD = dbc.frame_id(dbc.BrakeCmd)
BENCH = dbc.frame_id(dbc.BenchControl)


class Clock:
    """A settable SecOC clock [us]."""

    def __init__(self, t_us: int = 1_700_000_000_000_000) -> None:
        self.t_us = t_us

    def __call__(self) -> int:
        return self.t_us


def ws(counter: int, seq: int, w: float = 80.0) -> dbc.WheelSpeed:
    return dbc.WheelSpeed(counter, dbc.SensorStatus.OK, seq, w, 1000.0)


# -- the layer itself ---------------------------------------------------------------------


@pytest.mark.parametrize("name", ["BrakeCmd", "WheelSpeed", "VehicleSpeedRef", "BenchControl"])
def test_the_secured_frame_is_what_cantools_secoc_makes(name: str) -> None:
    key = os.urandom(16)
    spec = CODEC.spec(name)
    assert spec.secoc is not None
    tx = SecOC(key).tx(spec.secoc)
    rng = np.random.default_rng(1)
    msg = cantools_message(spec.message)
    for _ in range(50):
        payload = bytes(rng.integers(0, 256, 8, dtype=np.uint8)) + bytes(8)
        now_us = int(rng.integers(0, 1 << 62))
        ours = tx.protect(payload, now_us)

        def authenticator(_msg: object, data: bytes, _fv: int) -> bytes:
            return tx.auth.full_mac(bytes(data))

        theirs = apply_authenticator(payload, msg, authenticator, tx.freshness)
        assert ours == bytes(theirs)


def test_the_layout_is_checked_when_the_dbc_is_loaded(tmp_path: Path) -> None:
    text = dbc.DBC_PATH.read_text()
    bad = text.replace('BA_ "SecOCAuthTxBits" BO_ 160 32;', 'BA_ "SecOCAuthTxBits" BO_ 160 24;')
    path = tmp_path / "bad.dbc"
    path.write_text(bad)
    with pytest.raises(LayoutError, match="BrakeCmd: SecOC layout needs 15 bytes"):
        Codec(load_database(path))
    moved = text.replace(" SG_ WheelSpeed_MAC : 103|32@0+", " SG_ WheelSpeed_MAC : 111|24@0+")
    path = tmp_path / "moved.dbc"  # (load_database caches by path)
    path.write_text(moved.replace(" SG_ WheelSpeed_Freshness : 71|32@0+", " SG_ WheelSpeed_Freshness : 71|40@0+"))
    with pytest.raises(LayoutError, match="WheelSpeed_Freshness"):
        secoc_layout(load_database(path).get_message_by_name("WheelSpeed"))


def test_keygen_writes_a_private_key_and_refuses_to_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "k"
    dbc.keygen(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(dbc.load_key(path)) == 16
    with pytest.raises(dbc.KeyFileError, match="exists already"):
        dbc.keygen(path)
    (tmp_path / "bad").write_text("not a key\n")
    with pytest.raises(dbc.KeyFileError, match="not a 128-bit key"):
        dbc.load_key(tmp_path / "bad")
    with pytest.raises(dbc.KeyFileError, match="missing"):
        dbc.load_key(tmp_path / "missing")


def test_a_forged_frame_moves_neither_the_counter_nor_the_freshness() -> None:
    clock = Clock()
    key = SecOC(os.urandom(16), clock)
    sender, forger = CODEC.transmitter(key), CODEC.transmitter(SecOC(os.urandom(16), clock))
    rx = CODEC.receiver(accept=(dbc.WheelSpeed,), secoc=key)
    assert isinstance(rx.receive(*sender.encode(ws(0, 0))), dbc.WheelSpeed)
    ref = rx.freshness(dbc.WheelSpeed)
    for k in range(1, 40):  # the forger always sends the counter the receiver expects next, first
        clock.t_us += 1000
        forged = rx.receive(*forger.encode(ws(k & 0xF, k, 0.0)))
        assert forged == Rejected(WS, Rejection.BAD_MAC, "WheelSpeed")
        assert rx.freshness(dbc.WheelSpeed) == ref
        genuine = rx.receive(*sender.encode(ws(k & 0xF, k)))
        assert isinstance(genuine, dbc.WheelSpeed) and genuine.seq == k
        ref = rx.freshness(dbc.WheelSpeed)


def test_a_replay_is_stale_within_a_run_and_across_runs() -> None:
    clock = Clock()
    key = SecOC(os.urandom(16), clock)
    tx = CODEC.transmitter(key)
    rx = CODEC.receiver(accept=(dbc.WheelSpeed,), secoc=key)
    old = [tx.encode(ws(k & 0xF, k)) for k in range(5)]
    for frame in old:
        clock.t_us += 1000
        assert isinstance(rx.receive(*frame), dbc.WheelSpeed)
    for frame in old:  # the same frames again: authentic, not fresh
        assert rx.receive(*frame).reason is Rejection.STALE_FRESHNESS
    fresh_rx = CODEC.receiver(accept=(dbc.WheelSpeed,), secoc=key)  # a node started later
    clock.t_us += int(2 * MAX_AGE_S * 1e6)
    assert fresh_rx.receive(*old[0]).reason is Rejection.STALE_FRESHNESS
    clock.t_us += 1000
    assert isinstance(fresh_rx.receive(*tx.encode(ws(5, 5))), dbc.WheelSpeed)


def test_bench_control_rules() -> None:
    start = dbc.BenchControl(dbc.BenchCommand.START, dbc.BenchMode.LOCKSTEP, 1, 0)
    stop = dbc.BenchControl(dbc.BenchCommand.STOP, dbc.BenchMode.LOCKSTEP, 2, 0)
    reset = dbc.BenchControl(dbc.BenchCommand.RESET, dbc.BenchMode.LOCKSTEP, 3, 0)
    assert bench_verdict(NodeState.IDLE, start, None) is BenchVerdict.START
    assert bench_verdict(NodeState.IDLE, start, dbc.BenchMode.REALTIME) is BenchVerdict.REFUSED
    assert bench_verdict(NodeState.RUNNING, start, None) is BenchVerdict.REFUSED
    assert bench_verdict(NodeState.IDLE, reset, None) is BenchVerdict.REFUSED
    assert bench_verdict(NodeState.RUNNING, reset, None) is BenchVerdict.RESET
    assert bench_verdict(NodeState.RUNNING, stop, None) is BenchVerdict.STOP


def test_an_authenticated_start_never_changes_a_running_ecus_timing_mode() -> None:
    clock = Clock()
    key = SecOC(os.urandom(16), clock)
    node = EcuNode(ecu_config(load("paper-fig5")), secoc=key)
    plant_tx = CODEC.transmitter(key)
    reaction = node.receive(CanFrame(*plant_tx.encode(ws(0, 0))), 0.0)
    assert reaction.frames and not node.lockstep  # running, in real time
    clock.t_us += 1000
    start = dbc.BenchControl(dbc.BenchCommand.START, dbc.BenchMode.LOCKSTEP, 1, 0)
    node.receive(CanFrame(*plant_tx.encode(start)), 0.001)
    assert not node.lockstep and node.bench_log.entries[-1]["verdict"] == "REFUSED"
    clock.t_us += 1000
    stop = dbc.BenchControl(dbc.BenchCommand.STOP, dbc.BenchMode.REALTIME, 2, 0, dbc.BenchReason.OPERATOR)
    node.receive(CanFrame(*plant_tx.encode(stop)), 0.002)
    assert node.stop_requested and node.bench_log.unexpected_end()
    assert "reason OPERATOR" in node.bench_log.line()
    assert "BENCH_REFUSED" in node.memory.as_dict() and "BENCH_STOP_OPERATOR" in node.memory.as_dict()


# -- a third node on the bus --------------------------------------------------------------


def _physics(run) -> dict[str, np.ndarray]:
    """The stop, without the wall-clock handling time."""
    return {k: v for k, v in run.trace().items() if k != "handle_us"}


def _assert_same_stop(a, b) -> None:
    ta, tb = _physics(a), _physics(b)
    assert ta.keys() == tb.keys()
    for k in ta:
        np.testing.assert_array_equal(ta[k], tb[k], err_msg=k)


@pytest.fixture(scope="module")
def doc():
    return load("paper-fig5")


@pytest.fixture(scope="module")
def reference(doc):
    """An unattacked lockstep run with a known key, and every frame it put on the bus."""
    key = SecOC(os.urandom(16))
    capture: list[list[CanFrame]] = []

    def record(k: int, seen: list[CanFrame]) -> tuple[list[CanFrame], list[CanFrame]]:
        capture.append(list(seen))
        return [], []

    run = run_lockstep(doc, secoc=key, attacker=record)
    return key, run, capture


def test_forged_and_replayed_frames_are_never_acted_on(doc, reference) -> None:
    key, clean, capture = reference
    forger = CODEC.transmitter(SecOC(os.urandom(16)))  # a valid E2E CRC and counter, the wrong key
    sent = {"forged_ws": 0, "forged_cmd": 0, "forged_bench": 0, "replayed_ecu": 0, "replayed_plant": 0}
    bench_cmds = [dbc.BenchCommand.STOP, dbc.BenchCommand.RESET, dbc.BenchCommand.START]

    def attack(k: int, seen: list[CanFrame]) -> tuple[list[CanFrame], list[CanFrame]]:
        to_ecu, to_plant = [], []
        for f in seen:
            if f.arbitration_id == WS:  # the next counter, so that E2E alone would take it
                real = CODEC.decode(WS, f.data)
                to_ecu.append(CanFrame(*forger.encode(real._replace(counter=(real.counter + 1) & 0xF,
                                                                    wheel_speed_meas=0.0))))  # fmt: skip
                sent["forged_ws"] += 1
            elif f.arbitration_id == CMD:
                real = CODEC.decode(CMD, f.data)
                to_plant.append(CanFrame(*forger.encode(real._replace(counter=(real.counter + 1) & 0xF,
                                                                      brake_torque_req=6000.0))))  # fmt: skip
                sent["forged_cmd"] += 1
        if k % 50 == 0:
            cmd = dbc.BenchControl(bench_cmds[(k // 50) % 3], dbc.BenchMode.REALTIME, k & 0xFF, 0)
            frame = CanFrame(*forger.encode(cmd))
            to_ecu.append(frame)
            to_plant.append(frame)
            sent["forged_bench"] += 1
        if k < len(capture):  # the earlier run's frames of the same period, same key
            for f in capture[k]:
                if f.arbitration_id in (WS, dbc.frame_id(dbc.VehicleSpeedRef)):
                    to_ecu.append(f)
                    sent["replayed_ecu"] += 1
                elif f.arbitration_id == CMD:
                    to_plant.append(f)
                    sent["replayed_plant"] += 1
        return to_ecu, to_plant

    attacked = run_lockstep(doc, secoc=key, attacker=attack)
    _assert_same_stop(clean, attacked)
    assert attacked.plant.stopped and not attacked.plant.stop_requested
    ecu, plant = attacked.ecu, attacked.plant
    assert ecu is not None and not ecu.stop_requested
    assert ecu.rejections == {"BAD_MAC": sent["forged_ws"] + sent["forged_bench"],
                              "STALE_FRESHNESS": sent["replayed_ecu"]}  # fmt: skip
    assert plant.counters.rejections == {"BAD_MAC": sent["forged_cmd"] + sent["forged_bench"],
                                         "STALE_FRESHNESS": sent["replayed_plant"]}  # fmt: skip
    assert ecu.bench_log.entries == [] and plant.bench_log.entries == []
    assert {"BAD_MAC", "STALE_FRESHNESS"} <= set(ecu.memory.as_dict())
    ids_ecu, ids_plant = ecu.ids.report(), plant.ids.report()
    assert {"0x0B0", "0x300"} <= set(ids_ecu) and "AUTH_BURST" in ids_ecu["0x0B0"] and "TOO_FAST" in ids_ecu["0x0B0"]
    assert {"0x0A0", "0x300"} <= set(ids_plant) and "AUTH_BURST" in ids_plant["0x0A0"]
    assert "COUNTER_CLASH" in ids_ecu["0x0B0"]
    assert clean.ecu is not None and clean.ecu.ids.report() == {} and clean.plant.ids.report() == {}


def test_random_cangen_traffic_never_ends_a_run(doc, reference) -> None:
    key, clean, _ = reference
    rng = np.random.default_rng(7)
    ids = [WS, CMD, BENCH, dbc.frame_id(dbc.VehicleSpeedRef), 0x123, 0x7FF]

    def cangen(k: int, seen: list[CanFrame]) -> tuple[list[CanFrame], list[CanFrame]]:
        out = []
        for _ in range(2):
            n = int(rng.choice([0, 3, 8, 12, 16, 64]))
            out.append(CanFrame(int(rng.choice(ids)), bytes(rng.integers(0, 256, n, dtype=np.uint8)),
                                int(rng.choice([0, 0, 0, dbc.REMOTE, dbc.EXTENDED]))))  # fmt: skip
        return out, list(out)

    attacked = run_lockstep(doc, secoc=key, attacker=cangen)
    _assert_same_stop(clean, attacked)
    assert attacked.ecu is not None and not attacked.ecu.stop_requested and not attacked.plant.stop_requested
    assert sum(attacked.ecu.rejections.values()) > 0


def test_the_nodes_read_no_clock_their_driver_gives_the_freshness_time() -> None:
    """Sans I/O: with SecOC on, the in-process driver gives both nodes the freshness time, so
    a SecOC clock that fails when read is never read, and every frame is still accepted."""

    def no_clock() -> int:
        raise AssertionError("a node read the SecOC clock")

    run = run_lockstep(load("dry"), max_periods=200, secoc=SecOC(os.urandom(16), no_clock))
    assert run.periods == 200 and run.ecu is not None
    assert run.ecu.handled == 200 and not run.ecu.rejections and not run.plant.counters.rejections
