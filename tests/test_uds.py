"""UDS on the ECU (``ecu.uds``): the server's tables and every negative response, fed
requests directly; over python-can's virtual bus with udsoncan's client (``abs-bench
uds``'s connection), while the ECU and the plant run with a 20-period WheelSpeed drop, the
UDS server in its diagnostic task (``ecu.diag_task``, here a thread) reading the board the
ECU's shell publishes (``ecu.diag_board``); and ``abs-ecu`` on the hub, its diagnostic
task a process under SCHED_IDLE that does not outlive it."""

from __future__ import annotations

import itertools
import struct
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import can
import pytest
import udsoncan

import dbc
from ecu import uds
from ecu.bus_node import EcuNode
from ecu.config import ecu_config
from ecu.diag_board import DiagBoard, DiagView
from ecu.diag_task import DIAG_IDS, DiagTask
from ecu.shell import EcuShell
from plant_emulator.bus_node import PlantNode
from plant_emulator.config import plant_config
from plant_emulator.shell import PlantShell
from scenarios.common import read_run
from scenarios.faults import parse_fault
from scenarios.reader import load
from tests.test_nodes import Ecu, ref_frame, ws_frame
from tools import cli
from tools.cli.uds import connect

pytestmark = pytest.mark.faults
_channels = itertools.count()


def nrc(resp: bytes | None, sid: int) -> int:
    assert resp is not None and resp[:2] == bytes([0x7F, sid]) and len(resp) == 3, resp
    return resp[2]


@pytest.fixture
def ecu() -> Ecu:
    e = Ecu()
    for k in range(5):
        e.period(k)
    return e


def server(e: Ecu) -> uds.UdsServer:
    """The UDS server of a hand-fed ECU, reading the node's state at each request."""
    if not hasattr(e, "uds"):
        e.uds = uds.UdsServer(e.node.cfg, lambda: DiagView.of(e.node))
    return e.uds


def ask(e: Ecu, req: bytes, now_s: float = 0.0) -> bytes | None:
    return server(e).handle(req, now_s)


# --- the server alone ---------------------------------------------------------------------


def test_every_fault_kind_of_the_ecu_has_a_distinct_dtc() -> None:
    import ecu

    kinds = {r.name for r in dbc.Rejection}
    kinds |= set(__import__("re").findall(r'"([A-Z_]+)"', (Path(ecu.__file__).parent / "supervisor.py").read_text()))  # the source: a compiled module has none
    assert kinds <= {d.fault for d in uds.DTCS}
    assert len({d.number for d in uds.DTCS}) == len(uds.DTCS) == len({d.fault for d in uds.DTCS})
    assert uds.DTC_BY_NUMBER[0xD01087].code == "U1010-87" and uds.DTC_BY_NUMBER[0x502064].code == "C1020-64"


@pytest.mark.parametrize(("req", "code"), [
    (b"\x27\x01", uds.SERVICE_NOT_SUPPORTED),  # SecurityAccess: not served
    (b"\x31\x01\x02\x03", uds.SERVICE_NOT_SUPPORTED),
    (b"\x85\x02", uds.SERVICE_NOT_IN_SESSION),  # ControlDTCSetting: extended session only
    (b"\x10", uds.INCORRECT_LENGTH),
    (b"\x10\x03\x00", uds.INCORRECT_LENGTH),
    (b"\x3e", uds.INCORRECT_LENGTH),
    (b"\x3e\x00\x00", uds.INCORRECT_LENGTH),
    (b"\x22\x01", uds.INCORRECT_LENGTH),
    (b"\x22\x01\x01\x01", uds.INCORRECT_LENGTH),
    (b"\x19", uds.INCORRECT_LENGTH),
    (b"\x19\x01", uds.INCORRECT_LENGTH),
    (b"\x19\x02\xff\x00", uds.INCORRECT_LENGTH),
    (b"\x19\x0a\xff", uds.INCORRECT_LENGTH),
    (b"\x14\xff\xff", uds.INCORRECT_LENGTH),
    (b"\x14\xff\xff\xff\xff", uds.INCORRECT_LENGTH),
    (b"\x10\x02", uds.SUB_FUNCTION_NOT_SUPPORTED),  # programming session
    (b"\x3e\x01", uds.SUB_FUNCTION_NOT_SUPPORTED),
    (b"\x19\x04\x00\x00\x00\x01", uds.SUB_FUNCTION_NOT_SUPPORTED),
    (b"\x22\x12\x34", uds.REQUEST_OUT_OF_RANGE),  # unknown DID
    (b"\x22\x01\x01\x12\x34", uds.REQUEST_OUT_OF_RANGE),
    (b"\x22\x01\x20", uds.REQUEST_OUT_OF_RANGE),  # extended-session DID in the default session
    (b"\x14\x12\x34\x56", uds.REQUEST_OUT_OF_RANGE),  # not a DTC group
    (b"\x22" + b"\x02\x01" * 200, uds.RESPONSE_TOO_LONG),  # 200 x 26 bytes > 4095
])  # fmt: skip
def test_negative_responses(ecu: Ecu, req: bytes, code: int) -> None:
    assert nrc(ask(ecu, req), req[0]) == code


def test_negative_responses_in_the_extended_session(ecu: Ecu) -> None:
    assert ask(ecu, b"\x10\x03") == b"\x50\x03" + struct.pack(">HH", 50, 500)
    assert nrc(ask(ecu, b"\x85\x05"), 0x85) == uds.SUB_FUNCTION_NOT_SUPPORTED
    assert ask(ecu, b"\x22\x01\x20")[:3] == b"\x62\x01\x20"  # readable now


def test_live_data_before_any_period_is_conditions_not_correct() -> None:
    e = Ecu()
    assert nrc(ask(e, b"\x22\x01\x01"), 0x22) == uds.CONDITIONS_NOT_CORRECT
    assert ask(e, b"\x22\x03\x00") == b"\x62\x03\x00" + struct.pack(">H", 1000)  # calibration is there


def test_positive_responses_and_suppression(ecu: Ecu) -> None:
    out = ecu.node.last_out
    slip = ask(ecu, b"\x22\x01\x01")
    assert slip[:3] == b"\x62\x01\x01" and struct.unpack(">h", slip[3:])[0] == round(out.slip_est * 1e4)
    two = ask(ecu, b"\x22\x01\x03\xf1\x86")
    assert two == b"\x62\x01\x03" + bytes([int(out.mode)]) + b"\xf1\x86\x01"
    assert ask(ecu, b"\x3e\x00") == b"\x7e\x00"
    assert ask(ecu, b"\x3e\x80") is None  # suppressPosRspMsgIndicationBit
    assert ask(ecu, b"\x10\x83") is None and server(ecu).session == uds.EXTENDED
    assert ask(ecu, b"\x22\xf1\x95")[3:].decode().startswith("abs-bench")
    assert ask(ecu, b"") is None


def test_the_extended_session_ends_after_s3_without_requests(ecu: Ecu) -> None:
    ask(ecu, b"\x10\x03", 0.0)
    assert ask(ecu, b"\x22\xf1\x86", 4.0)[3] == uds.EXTENDED
    assert ask(ecu, b"\x22\xf1\x86", 4.0 + uds.S3_S + 0.1)[3] == uds.DEFAULT


def _statuses(e: Ecu, mask: int = 0xFF) -> dict[int, int]:
    resp = ask(e, bytes([0x19, 0x02, mask]))
    assert resp[:3] == bytes([0x59, 0x02, uds.AVAILABILITY_MASK])
    body = resp[3:]
    return {int.from_bytes(body[i : i + 3], "big"): body[i + 3] for i in range(0, len(body), 4)}


def _count(e: Ecu, mask: int = 0xFF) -> int:
    resp = ask(e, bytes([0x19, 0x01, mask]))
    assert resp[:4] == bytes([0x59, 0x01, uds.AVAILABILITY_MASK, uds.DTC_FORMAT_ISO14229])
    return int.from_bytes(resp[4:], "big")


def test_dtc_status_bits_follow_the_fault_memory(ecu: Ecu) -> None:
    timeout, lost, skipped = 0xD01087, 0xD01187, 0xD01182
    assert _count(ecu) == 0 and _statuses(ecu) == {}
    # 20 periods missing: the first frame after them skips the E2E counter (rejected), the
    # next shows the gap: timeout (fallback) and lost frames
    for k in range(25, 28):
        ecu.period(k)
    st = _statuses(ecu)
    assert st[timeout] == uds.TEST_FAILED | 0x2E | uds.WARNING_INDICATOR  # holds: fallback on
    assert st[lost] == st[skipped] == 0x2E  # reported, then passed: confirmed, pending
    assert _count(ecu, uds.CONFIRMED) == 3 and _count(ecu, uds.TEST_FAILED) == 1
    for k in range(28, 40):  # recovered
        ecu.period(k)
    assert _statuses(ecu)[timeout] == 0x2E
    supported = ask(ecu, b"\x19\x0a")
    assert len(supported) == 3 + 4 * len(uds.DTCS)
    # clear one, then all: counts start again from the clear; the run's own record keeps them
    assert ask(ecu, b"\x14\xd0\x11\x87") == b"\x54"
    assert set(_statuses(ecu)) == {timeout, skipped}
    assert ask(ecu, b"\x14\xff\xff\xff") == b"\x54"
    assert _statuses(ecu, 0x10) != {}  # no test completed since the clear yet
    ecu.period(40)
    assert _count(ecu) == 0
    assert ecu.node.memory.records["LOST_FRAMES"].count == 21


def test_control_dtc_setting_off_freezes_the_statuses(ecu: Ecu) -> None:
    ask(ecu, b"\x10\x03")
    assert ask(ecu, b"\x85\x02") == b"\xc5\x02"
    for k in range(25, 28):
        ecu.period(k)
    assert _count(ecu) == 0  # the drop happened with DTC setting off
    assert ask(ecu, b"\x10\x01")[:2] == b"\x50\x01"  # the default session turns it on again
    assert _count(ecu) == 3


# --- over the bus with udsoncan -----------------------------------------------------------


@contextmanager
def diag_task(node: EcuNode, board: DiagBoard, channel: str) -> Iterator[DiagTask]:
    """The ECU's diagnostic task on a virtual channel, in a thread (``abs-ecu`` forks it)."""
    task = DiagTask(node.cfg, board, "virtual", channel)
    stop = threading.Event()
    th = threading.Thread(target=task.run, args=(stop.is_set,), daemon=True)
    th.start()
    try:
        yield task
    finally:
        stop.set()
        th.join(5)
        task.close()


@contextmanager
def ecu_on_bus(scenario: str = "paper-fig5") -> Iterator[tuple[str, EcuNode, can.BusABC, DiagTask]]:
    """An ECU shell on a fresh virtual channel in a thread, its diagnostic task beside it,
    and a bus to feed it. The shell's connection refuses the diagnostic frames, as in ``abs-ecu``."""
    ch = f"uds-{next(_channels)}"
    ecu_bus, feed = dbc.open_bus("virtual", ch, refuse=DIAG_IDS), can.Bus(interface="virtual", channel=ch)
    node = EcuNode(ecu_config(load(scenario)))
    board = DiagBoard()
    th = threading.Thread(target=EcuShell(node, ecu_bus, board).run, daemon=True)
    th.start()
    try:
        with diag_task(node, board, ch) as task:
            yield ch, node, feed, task
    finally:
        node.stop_requested = True
        th.join(5)
        ecu_bus.shutdown()
        feed.shutdown()


def test_udsoncan_client_multi_frame_responses_and_requests_and_nrcs() -> None:
    with ecu_on_bus() as (ch, node, feed, task):
        for k in range(3):  # one period at a time: frames queued together get only the newest answered
            feed.send(dbc.message_of(ref_frame(k)))
            feed.send(dbc.message_of(ws_frame(k)))
            deadline = time.monotonic() + 5.0
            while node.handled <= k and time.monotonic() < deadline:
                time.sleep(0.001)
        with connect("virtual", ch) as client:
            live = client.read_data_by_identifier(0x0110).service_data.values[0x0110]  # 10 bytes: FF + CF
            assert live["slip"] == pytest.approx(node.last_out.slip_est, abs=1e-4)
            counters = client.read_data_by_identifier(0x0201).service_data.values[0x0201]  # 27 bytes
            assert counters["periods"] == 3
            many = client.read_data_by_identifier([0x0100, 0x0101, 0x0102, 0x0103, 0x0300, 0xF195])  # multi-frame request
            assert many.service_data.values[0x0300] == 1000
            assert many.service_data.values[0xF195].startswith("abs-bench")
            with pytest.raises(udsoncan.exceptions.NegativeResponseException) as exc:
                client.read_data_by_identifier(0x0120)
            assert exc.value.response.code == uds.REQUEST_OUT_OF_RANGE
            with pytest.raises(udsoncan.exceptions.NegativeResponseException) as exc:
                client.control_dtc_setting(udsoncan.services.ControlDTCSetting.SettingType.off)
            assert exc.value.response.code == uds.SERVICE_NOT_IN_SESSION
            client.change_session(uds.EXTENDED)
            assert "gain_k" in client.read_data_by_identifier(0x0120).service_data.values[0x0120]
            client.tester_present()
            client.change_session(uds.DEFAULT)
        assert task.errors == 0 and task.requests >= 9


def test_the_cli_prints_dtcs_and_one_line_errors(capsys: pytest.CaptureFixture[str]) -> None:
    with ecu_on_bus() as (ch, node, feed, task):
        for k in (0, 1, 30, 31):
            feed.send(dbc.message_of(ref_frame(k)))
            feed.send(dbc.message_of(ws_frame(k)))
        deadline = time.monotonic() + 5
        while node.handled < 3 and time.monotonic() < deadline:  # frame 30 skips the E2E counter
            time.sleep(0.01)
        assert cli.main(["uds", "--interface", "virtual", "--channel", ch, "read-dtc"]) == 0
        out = capsys.readouterr().out
        assert "0xD01087 U1010-87 WHEEL_SPEED_TIMEOUT" in out and "confirmedDTC" in out
        assert cli.main(["uds", "--interface", "virtual", "--channel", ch, "read", "0x0120"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "negative response 0x31" in err and "ReadDataByIdentifier" in err
        assert cli.main(["uds", "--interface", "virtual", "--channel", ch, "read", "0x4242"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "0x4242" in err
    assert cli.main(["uds", "--interface", "remote", "read-dtc"]) == 2
    assert "HOST:PORT" in capsys.readouterr().err


def test_a_tester_reads_clears_and_rereads_dtcs_while_the_ecu_runs_a_stop_with_a_drop() -> None:
    """A lockstep run in threads on the virtual bus, WheelSpeed dropped for 20 periods at
    0.1 s: while it runs, the tester reads the DTCs with their status bits, the live slip,
    clears the DTCs and reads none afterwards."""
    doc = load("paper-fig5")
    run = read_run(doc)
    drop = parse_fault("drop@100ms+20ms", run.period_s)
    ch = f"uds-{next(_channels)}"
    buses = [dbc.open_bus("virtual", ch, refuse=DIAG_IDS), *(can.Bus(interface="virtual", channel=ch) for _ in range(2))]
    ecu = EcuNode(ecu_config(doc))
    board = DiagBoard()
    plant = PlantNode(plant_config(doc), end_time_s=run.end_time_s, stop_speed_mps=run.stop_speed_mps, lockstep=True,
                      faults=(drop,))  # fmt: skip
    pshell = PlantShell(plant, buses[1], cmd_timeout_s=1.0)
    threads = [threading.Thread(target=EcuShell(ecu, buses[0], board).run, daemon=True),
               threading.Thread(target=lambda: pshell.wait_start(10) and pshell.run(False), daemon=True)]  # fmt: skip
    for th in threads:
        th.start()
    stack = ExitStack()
    try:
        stack.enter_context(diag_task(ecu, board, ch))
        time.sleep(0.05)
        buses[2].send(dbc.message_of(dbc.CanFrame(*dbc.get_codec().encode(
            dbc.BenchControl(dbc.BenchCommand.START, dbc.BenchMode.LOCKSTEP, 1, 0)))))  # fmt: skip
        with connect("virtual", ch) as client:
            deadline = time.monotonic() + 60
            while client.get_number_of_dtc_by_status_mask(uds.CONFIRMED).service_data.dtc_count < 2:
                assert time.monotonic() < deadline, "no DTC after the drop"
                time.sleep(0.005)
            dtcs = {d.id: d.status for d in client.get_dtc_by_status_mask(0xFF).service_data.dtcs}
            slip = client.read_data_by_identifier(0x0101).service_data.values[0x0101]
            running_at_read = threads[1].is_alive() and ecu.handled > 0
            client.clear_dtc(uds.ALL_DTCS)
            time.sleep(0.01)  # at least one period passes: its tests complete
            after = client.get_number_of_dtc_by_status_mask(0xFF).service_data.dtc_count
            still_running = threads[1].is_alive()
        timeout = dtcs[0xD01087]
        assert timeout.confirmed and timeout.pending and timeout.test_failed_this_operation_cycle
        assert timeout.test_failed_since_last_clear and not timeout.test_not_completed_since_last_clear
        assert dtcs[0xD01187].confirmed  # LOST_FRAMES: the 20 periods in the sequence
        assert set(dtcs) <= {0xD01087, 0xD01187, 0xD01182}  # and the E2E counter skipped after the drop
        assert -0.3 < slip < 0.0  # braking: a live, negative slip
        assert running_at_read and still_running, "the run ended before the tester was done"
        assert after == 0
        assert ecu.memory.records["LOST_FRAMES"].count >= 20  # the run's own record keeps every fault
    finally:
        plant.stop_requested = ecu.stop_requested = True
        for th in threads:
            th.join(10)
        stack.close()
        for b in buses:
            b.shutdown()


# --- the diagnostic task apart from the control loop --------------------------------------


def test_the_board_carries_the_nodes_state_to_the_server(ecu: Ecu) -> None:
    board = DiagBoard()
    assert not board.read().published and not board.read().has_output
    for k in range(25, 28):  # the drop: fault records, fallback
        ecu.period(k)
    board.publish_node(ecu.node)
    seen, direct = board.read(), DiagView.of(ecu.node)
    assert seen.published and seen.values == direct.values
    assert seen.records["WHEEL_SPEED_TIMEOUT"][0] == 1 and seen.fallback
    assert seen.handled == ecu.node.handled and seen.slip == ecu.node.last_out.slip_est


def test_a_reader_in_another_process_never_sees_a_half_written_snapshot() -> None:
    """A forked writer publishes snapshots whose every value is its sequence number; the
    reader (this process, on the other CPU) must only ever see whole ones."""
    import multiprocessing

    from ecu import diag_board

    board = DiagBoard()
    n = len(diag_board.FIELDS) + len(uds.REASONS) + 2 * len(uds.DTC_FAULTS)
    ctx = multiprocessing.get_context("fork")
    go, enough = ctx.Event(), ctx.Event()

    def write() -> None:
        go.wait(5)
        k, end = 0, time.monotonic() + 10
        # Back to back, a few microseconds apart (far above the ECU's rate), and on past the
        # first 100,000 until the reader has seen three: on a loaded machine they can all
        # land before the reader runs (one clean-clone CI run saw two).
        while (k < 100_000 or not enough.is_set()) and time.monotonic() < end:
            k += 1
            board.publish([float(k)] * n)
            for _ in range(20):
                pass

    writer = ctx.Process(target=write, daemon=True)
    writer.start()
    go.set()
    seen = set()
    deadline = time.monotonic() + 10
    try:
        while writer.is_alive() and time.monotonic() < deadline:
            body = board.read()
            values = {body.speed_mps, body.slip, float(body.handled), body.period_time_s,
                      *(float(c) for c, _ in body.records.values())}  # fmt: skip
            assert len(values) == 1, f"a torn snapshot: {body.values}"
            seen |= values
            if len(seen) >= 3:
                enough.set()
    finally:
        writer.join(10)
    assert len(seen) >= 3  # the reads overlapped the writes


def test_a_connection_refusing_the_diagnostic_ids_gets_every_other_frame() -> None:
    ch = f"uds-{next(_channels)}"
    with dbc.open_bus("virtual", ch, refuse=DIAG_IDS) as ecu_bus, can.Bus(interface="virtual", channel=ch) as tx:
        for i in range(0x800):
            tx.send(can.Message(arbitration_id=i, data=b"\x00", is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x7E0, data=b"\x00", is_extended_id=True))  # an extended 0x7E0 is another ID
        got = []
        while (m := ecu_bus.recv(0.05)) is not None:  # recv(0) returns None after a refused frame
            got.append((m.arbitration_id, m.is_extended_id))
    assert got == [(i, False) for i in range(0x800) if i not in DIAG_IDS] + [(0x7E0, True)]
    assert len(dbc.bus.passing_all_but(DIAG_IDS)) <= 2 * 11 + 1


def test_the_kernel_filter_takes_only_identifiers_one_mask_covers() -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s, pytest.raises(ValueError, match="one identifier"):
        dbc.bus.refuse_on_socket(s, (0x7E0, 0x7E9))  # they differ in two bits: a mask would cover four


def test_abs_ecu_serves_uds_from_a_sched_idle_task_that_does_not_outlive_it(tmp_path: Path) -> None:
    """``abs-ecu`` on the hub: its diagnostic task is a child process under SCHED_IDLE that
    answers a tester; killed with SIGKILL (no clean-up at all), the ECU leaves no task behind."""
    import os
    import signal
    import subprocess
    import sys

    from tools.rig.transport import Hub

    with Hub(tmp_path / "hub.txt") as hub:
        out = tmp_path / "ecu.txt"
        with open(out, "w") as fh:
            proc = subprocess.Popen([sys.executable, "-m", "ecu.node", "--scenario", "paper-fig5", "--no-auth",
                                     "--interface", "remote", "--channel", hub.channel],
                                    stdout=fh, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
        try:
            deadline = time.monotonic() + 60
            while "ready on" not in out.read_text() and time.monotonic() < deadline:
                assert proc.poll() is None, out.read_text()
                time.sleep(0.05)
            assert "diagnostics: can-isotp user-space stack" in out.read_text() and "SCHED_IDLE" in out.read_text()
            children = [int(p) for p in Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()]
            assert len(children) == 1 and os.sched_getscheduler(children[0]) == os.SCHED_IDLE
            with connect("remote", hub.channel) as client:
                assert client.read_data_by_identifier(0xF195).service_data.values[0xF195].startswith("abs-bench")
                with pytest.raises(udsoncan.exceptions.NegativeResponseException):
                    client.read_data_by_identifier(0x0101)  # conditionsNotCorrect: no period computed yet
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
            deadline = time.monotonic() + 5
            while Path(f"/proc/{children[0]}").exists() and time.monotonic() < deadline:
                time.sleep(0.05)
            state = Path(f"/proc/{children[0]}/stat").read_text().split()[2] if Path(f"/proc/{children[0]}").exists() else "gone"
            assert state in ("gone", "Z"), f"the diagnostic task outlived its ECU ({state})"
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
