"""``abs-bench bench``: pairing, the naive echo, step cost, the report's structure.

Never absolute times: these machines are shared and slow at random. Only structure, counts
and signs are checked.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

import dbc
from scenarios.reader import load
from tools.benchmark import echo, roundtrip, step_cost, suite
from tools.benchmark import table
from tools.benchmark.frame_profile import SECTIONS, profile
from tools.benchmark.inputs import offline_inputs
from tools.analysis.capture_log import capture_from_messages, pair_answers
from tools.rig.transport import Hub, Transport

HEADLINE = ("raw_roundtrip_p99_us", "naive_echo_p99_us", "ecu_reaction_p99_us", "ecu_step_us",
            "lockstep_realtime_factor", "lockstep_realtime_factor_pure", "plant_jitter_p99_us",
            "cangen_jitter_p99_us")  # fmt: skip


@pytest.fixture(scope="module")
def fig5_inputs():
    return offline_inputs(load("paper-fig5"))


# --- pairing ------------------------------------------------------------------------------


def test_pair_by_seq_counts_and_times_on_a_synthetic_capture():
    # (t_us, id, seq): request 0 answered after 100 us, 1 after 250 (and once more: an
    # extra), 2 never, 3 after 40; one answer to a seq never requested.
    frames = [
        (1000, 0x0B1, 0), (1001, 0x0B0, 0), (1101, 0x0A0, 0),
        (2001, 0x0B0, 1), (2251, 0x0A0, 1), (2300, 0x0A0, 1),
        (3001, 0x0B0, 2), (3500, 0x0A0, 77),
        (4001, 0x0B0, 3), (4041, 0x0A0, 3), (4050, 0x400, 3),
    ]  # fmt: skip
    t, ids, seq = (np.array(c) for c in zip(*frames))
    p = roundtrip.pair_by_seq(t, ids, seq)
    assert (p.requests, p.answered, p.unanswered, p.extra_answers, p.unknown_answers) == (4, 3, 1, 1, 1)
    assert p.reaction_us.tolist() == [100.0, 250.0, 40.0]
    skipped = roundtrip.pair_by_seq(t, ids, seq, skip=2)
    assert skipped.requests == 2 and skipped.reaction_us.tolist() == [40.0]


def test_pair_by_seq_takes_the_newest_request_of_a_seq_value_across_a_wrap():
    t = np.array([0, 10, 100, 130])
    ids = np.array([0x0B0, 0x0A0, 0x0B0, 0x0A0])
    seq = np.array([5, 5, 5, 5])  # 65536 periods apart on a real bus
    assert roundtrip.pair_by_seq(t, ids, seq).reaction_us.tolist() == [10.0, 30.0]


def test_pair_by_seq_agrees_with_the_capture_analysis_on_valid_frames(fig5_inputs):
    codec = dbc.get_codec()
    periods = roundtrip.request_messages(fig5_inputs, 40)
    msgs, t = [], 10.0
    for k, (vsr, ws) in enumerate(periods):
        for m in (vsr, ws):
            m.timestamp = t
            msgs.append(m)
            t += 10e-6
        if k % 7 != 3:  # some periods unanswered
            t += (50 + 13 * (k % 5)) * 1e-6
            bc = dbc.to_message(*codec.encode(dbc.BrakeCmd(k & 15, dbc.EcuMode.ABS_ACTIVE, k, 100.0, dbc.FaultFlag.NONE)))
            bc.timestamp = t
            msgs.append(bc)
        t += 1e-3
    cap = capture_from_messages(msgs)
    seq = cap.data[:, 2].astype(np.int64) | (cap.data[:, 3].astype(np.int64) << 8)
    ours = roundtrip.pair_by_seq(cap.t_us, cap.arbitration_id, seq)
    assert ours.unanswered == len(range(3, 40, 7))
    np.testing.assert_array_equal(ours.reaction_us, pair_answers(cap).reaction_us)


def test_request_messages_are_valid_frames_with_incrementing_seq_and_counter(fig5_inputs):
    rx = dbc.get_codec().receiver(accept=(dbc.WheelSpeed, dbc.VehicleSpeedRef))
    for k, (vsr, ws) in enumerate(roundtrip.request_messages(fig5_inputs, 40)):
        a, b = rx.receive_message(vsr), rx.receive_message(ws)
        assert isinstance(a, dbc.VehicleSpeedRef) and isinstance(b, dbc.WheelSpeed)
        assert a.seq == b.seq == k and a.counter == b.counter == k & 15


# --- the authenticated driver -------------------------------------------------------------


def test_secured_periods_are_authenticated_when_taken_and_the_ecu_accepts_them(tmp_path, fig5_inputs):
    from tools.benchmark.secured import SecuredPeriods

    dbc.keygen(tmp_path / "k")
    now = [1_000_000_000_000]
    periods = SecuredPeriods(fig5_inputs, 30, tmp_path / "k", clock_us=lambda: now[0])
    rx = dbc.get_codec().receiver(accept=(dbc.WheelSpeed, dbc.VehicleSpeedRef, dbc.BenchControl),
                                  secoc=dbc.SecOC(dbc.load_key(tmp_path / "k"), lambda: now[0]))  # fmt: skip
    now[0] += 5_000_000  # made long after construction: each frame's freshness is when it is taken
    assert isinstance(rx.receive_message(periods.start()), dbc.BenchControl)
    assert len(periods) == 30
    for k, (vsr, ws) in enumerate(periods):
        now[0] += 2000
        a, b = rx.receive_message(vsr), rx.receive_message(ws)
        assert isinstance(a, dbc.VehicleSpeedRef) and isinstance(b, dbc.WheelSpeed) and a.seq == b.seq == k
        assert rx.freshness(dbc.WheelSpeed) == now[0] - 2000
    # the list made ahead has no authenticator: refused by a node with the key
    vsr, ws = roundtrip.request_messages(fig5_inputs, 1)[0]
    assert rx.receive_message(ws).reason is dbc.Rejection.BAD_MAC
    # taken again (a replay of the same period) is a new freshness, not a replay
    assert isinstance(rx.receive_message(periods[0][1]), dbc.Rejected)  # seq 0 after seq 29: the E2E counter says no


def test_the_cross_check_names_brake_cmds_that_do_not_verify(tmp_path):
    from tools.benchmark import ecu_reaction

    dbc.keygen(tmp_path / "k")
    dbc.keygen(tmp_path / "other")
    t0 = 1_800_000_000.0
    good = dbc.get_codec().transmitter(dbc.SecOC(dbc.load_key(tmp_path / "k"), lambda: int(t0 * 1e6)))
    forged = dbc.get_codec().transmitter(dbc.SecOC(dbc.load_key(tmp_path / "other"), lambda: int(t0 * 1e6)))
    msgs = []
    for k, (ctr, tx) in enumerate(((0, good), (1, good), (2, forged), (2, good), (3, good))):  # a forgery slipped in
        m = dbc.to_message(*tx.encode(dbc.BrakeCmd(ctr, dbc.EcuMode.ABS_ACTIVE, ctr, 100.0, dbc.FaultFlag.NONE),
                                      int((t0 + k * 1e-3) * 1e6)))  # fmt: skip
        m.timestamp, m.channel = t0 + k * 1e-3 + 1e-4, "vcan0"
        msgs.append(m)
    path = tmp_path / "c.log"
    with can.CanutilsLogWriter(str(path)) as w:
        for m in msgs:
            w.on_message_received(m)
    answers, refused = ecu_reaction.authentic_answers(path, tmp_path / "k")
    assert answers == 5 and refused == {"BAD_MAC": 1}
    assert ecu_reaction.authentic_answers(path, tmp_path / "other")[1]["BAD_MAC"] == 4


# --- the naive echo -----------------------------------------------------------------------


def test_naive_echo_answers_every_request_in_process(fig5_inputs):
    import cantools

    driver = can.Bus(interface="virtual", channel="test-naive-echo")
    bus = can.Bus(interface="virtual", channel="test-naive-echo")
    try:
        node = echo.NaiveEcho(bus, cantools.database.load_file(str(echo.DEFAULT_DBC)))
        n = 30
        for vsr, ws in roundtrip.request_messages(fig5_inputs, n):
            driver.send(vsr)
            driver.send(ws)
            node.handle(bus.recv(1.0))
            node.handle(bus.recv(1.0))
        answers = [driver.recv(0) for _ in range(n)]
        assert driver.recv(0) is None
        assert [roundtrip.seq_of(m.data) for m in answers] == list(range(n))
        assert all(m.arbitration_id == roundtrip.ANSWER_ID for m in answers)
        assert node.answered == n
    finally:
        driver.shutdown()
        bus.shutdown()


def test_naive_echo_process_answers_every_request_over_the_hub(tmp_path, fig5_inputs):
    n, warmup = 30, 5
    with Hub(tmp_path / "hub.txt") as hub:
        t = Transport("remote", hub.channel, "test")
        periods = roundtrip.request_messages(fig5_inputs, warmup + n)
        r = roundtrip.measure_peer("naive", "test", echo.argv(sys.executable, "remote", hub.channel), t, periods,
                                   tmp_path, warmup=warmup)  # fmt: skip
    assert (r.requests, r.answered, r.unanswered, r.extra_answers, r.driver_timeouts) == (n, n, 0, 0, 0)
    assert r.stats.n == n and r.stats.p50_us > 0
    assert "naive-echo: 35 answered" in (tmp_path / "naive.txt").read_text()


# --- step cost and profile ----------------------------------------------------------------


def test_step_cost_is_positive_and_finite_and_replays_the_offline_run(fig5_inputs):
    c = step_cost.time_steps(fig5_inputs, "state", "paper-fig5", min_calls=1)
    assert c.calls == len(fig5_inputs) and c.replay_matches
    for v in (c.mean_us, c.p50_us, c.p99_us, c.max_us, c.cpu_mean_us):
        assert math.isfinite(v) and v > 0
    assert c.p50_us <= c.p99_us <= c.max_us


def test_frame_profile_sections_cover_handle_on_a_virtual_bus():
    p = profile(None, "virtual", periods=60, warmup=5, wait_s=0.0, top=5)
    assert set(p.sections_mean_us) == set(SECTIONS) and all(v >= 0 for v in p.sections_mean_us.values())
    assert p.sections_mean_us["step"] > 0 and p.sections_mean_us["send"] > 0
    assert p.frames_sent_per_period == pytest.approx(1.2, abs=0.05)
    assert 0 < len(p.hot_functions) <= 5


# --- report -------------------------------------------------------------------------------


def test_targets_without_both_figures_are_not_checked():
    doc = {"reaction": {"floor": {"stats": {"p99_us": 100.0}}, "naive": None, "ecu": {"stats": {"p99_us": 300.0}}},
           "lockstep": {"inprocess": {"realtime_factor": 60.0}}, "jitter": {"plant": {"cycle": {"jitter_p99_us": 5.0}}},
           "skipped": {"jitter:cangen": "no vcan"}, "step_cost": None}  # fmt: skip
    h = table.headline(doc)
    assert h["ecu_over_floor_p99"] == 3.0 and h["naive_echo_p99_us"] is None
    verdicts = {t["target"]: t["pass"] for t in table.targets(doc, h)}
    assert verdicts == {"ECU reaction p99 vs floor": True, "ECU reaction p99 vs naive echo": None,
                        "lockstep in one process": True, "plant jitter p99 vs cangen": None,
                        "ECU reaction p99 with a UDS tester polling every 10 ms": None,
                        "ECU reaction p99 with SecOC vs without": None}  # fmt: skip


def test_table_and_json_structure_with_a_tiny_run(tmp_path):
    doc = suite.run(tmp_path, Transport("remote", "", "test"), sizes=suite.Sizes(frames=15, rounds=2, step_calls=1),
                    stages=("reaction", "step_cost"), log=lambda s: None)  # fmt: skip
    doc = table.finish(doc)
    assert doc["errors"] == {}
    written = json.loads(table.write(doc, tmp_path).read_text())
    for key in (*HEADLINE, "transport", "machine", "targets", "reaction", "step_cost"):
        assert key in written, key
    assert written["transport"]["interface"] == "remote"
    assert {"cpu_model", "cores", "python", "kernel", "inside_guest"} <= set(written["machine"])
    for peer in ("floor", "naive", "ecu", "ecu_secoc"):
        r = written["reaction"][peer]
        assert (r["requests"], r["unanswered"], r["rounds"], len(r["captures"])) == (15, 0, 2, 2), (peer, r)
        assert set(r["stats"]) >= {"p50_us", "p90_us", "p99_us", "p999_us", "max_us"}
    # the bench's capture analysis agrees; with SecOC every BrakeCmd also verifies with the key
    assert written["reaction"]["ecu"]["notes"] == [] and written["reaction"]["ecu_secoc"]["notes"] == []
    assert written["ecu_over_floor_p99"] > 0 and written["ecu_over_naive_p99"] > 0
    assert written["ecu_secoc_over_ecu_p99"] > 0
    assert "SecOC" in written["reaction"]["ecu_secoc"]["what"] and "--no-auth" in written["reaction"]["ecu"]["what"]
    assert (tmp_path / "reaction" / "bench.key").stat().st_mode & 0o777 == 0o600
    assert all(t["pass"] in (True, False, None) for t in written["targets"])
    text = table.table(doc)
    for label in ("raw round trip (floor)", "naive echo", "abs-ecu reaction", "abs-ecu reaction with SecOC",
                  "ECU reaction p99 with SecOC vs without", "EcuCore.step", "| target |"):
        assert label in text
    assert "lockstep" in text and "not run" in text  # the stages left out say so


@pytest.mark.slow
def test_bench_command_writes_bench_json(tmp_path):
    run = subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--out", str(tmp_path), "--frames", "20"],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    doc = json.loads((Path(tmp_path) / "bench.json").read_text())
    for key in HEADLINE:
        assert key in doc, key
    for key in ("raw_roundtrip_p99_us", "naive_echo_p99_us", "ecu_reaction_p99_us", "ecu_step_us",
                "lockstep_realtime_factor", "lockstep_realtime_factor_pure", "plant_jitter_p99_us"):  # fmt: skip
        assert doc[key] is not None and doc[key] > 0, key
    assert set(doc["lockstep"]) == {"cores", "inprocess", "inprocess_secoc", "inprocess_pure", "remote", "socketcan"}
    assert doc["lockstep"]["inprocess_pure"]["native"].startswith("off")  # the plain sources, beside the build
    assert "no SecOC" in doc["lockstep"]["inprocess"]["what"] and "SecOC on" in doc["lockstep"]["inprocess_secoc"]["what"]
    assert "| target |" in run.stdout and "wrote" in run.stdout


@pytest.mark.vcan
def test_raw_floor_answers_every_request_on_vcan0(tmp_path, fig5_inputs):
    from tools.benchmark import floor
    from tools.rig.transport import vcan_present

    if not vcan_present("vcan0"):
        pytest.skip("no vcan0 here (run inside the guest: abs-bench vcan vm -- python -m pytest -m vcan)")
    t = Transport("socketcan", "vcan0", "test")
    periods = roundtrip.request_messages(fig5_inputs, 5 + 20)
    r = roundtrip.measure_peer("floor", "test", floor.argv(sys.executable, "socketcan", "vcan0"), t, periods,
                               tmp_path, warmup=5)  # fmt: skip
    assert (r.requests, r.answered, r.extra_answers, r.unknown_answers) == (20, 20, 0, 0)


def test_the_uds_target_compares_polled_with_idle_p99():
    def doc(ratio):
        stats = {"p99_us": 100.0}
        return {"reaction": {}, "uds": {"p99_ratio": ratio, "alone": {"stats": stats}, "polled": {"stats": stats}}}

    for ratio, ok in ((1.05, True), (1.2, False), (None, None)):
        verdicts = {t["target"]: t["pass"] for t in table.targets(doc(ratio), table.headline(doc(ratio)))}
        assert verdicts["ECU reaction p99 with a UDS tester polling every 10 ms"] is ok



def test_uds_load_classes_each_answer_by_the_testers_traffic_near_it(tmp_path):
    """The UDS stage's classes: an answered WheelSpeed with a UDS frame within 2 polls is
    polled, one with none within 5 polls is idle, one between is left out."""
    from tools.benchmark import uds_load

    ws_id, cmd_id = dbc.frame_id(dbc.WheelSpeed), dbc.frame_id(dbc.BrakeCmd)
    msgs, t = [], 1000.0
    for k, uds_at in enumerate((None, None, 0.005, 0.015, 0.040, None)):
        data = bytes([0, 0, k & 0xFF, k >> 8]) + bytes(4)
        msgs.append(can.Message(timestamp=t, arbitration_id=ws_id, data=data, is_extended_id=False))
        msgs.append(can.Message(timestamp=t + 0.001 * (k + 1), arbitration_id=cmd_id, data=data, is_extended_id=False))
        if uds_at is not None:
            msgs.append(can.Message(timestamp=t + uds_at, arbitration_id=0x7E0, data=bytes(8), is_extended_id=False))
        t += 0.1
    path = tmp_path / "cap.log"
    with can.CanutilsLogWriter(str(path), channel="vcan0") as w:
        for m in sorted(msgs, key=lambda m: m.timestamp):
            w.on_message_received(m)
    polled, idle = uds_load.classify(path, warmup=0)
    assert sorted(np.rint(polled / 1000).astype(int).tolist()) == [3, 4]  # UDS 5 and 15 ms away
    assert sorted(np.rint(idle / 1000).astype(int).tolist()) == [1, 2, 6]  # the 40 ms one is left out
