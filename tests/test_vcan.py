"""Real SocketCAN on vcan0: the users' path, with can-utils on the bus beside the nodes.

Two lockstep runs of paper-fig5 cut to 0.5 s, each shared by several tests:

* ``bench``: ``abs-bench run --interface socketcan --channel vcan0`` with ``candump -L vcan0``
  capturing beside it, and ``abs-bench sim`` of the same scenario (run in this process);
* ``noisy``: the README's manual run, ``abs-ecu`` and ``abs-plant --wait-start`` as two
  processes started by a ``cansend`` BenchControl START, with ``cangen`` random frames and
  ``cansend`` corrupted frames of our own messages on the same bus. What each node must
  reject is worked out from what was sent (cangen's ``-v`` log and the forged frames).

They need vcan0, can-utils and the project's venv, nothing else (``conftest.py`` skips them
where those are missing); ``make test-vcan`` runs them here or in the QEMU guest. Timeouts
are generous: inside the guest (TCG) a Python process takes tens of seconds to start.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import can
import cantools
import numpy as np
import pytest

import dbc
from tests.helpers import edited
from tools import cli
from tools.analysis.trace import read_csv

pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"
END_TIME = "0.5 s"  # 500 periods: long enough to settle (t > 0.2 s), short for the guest
PERIODS = 500
SLIP_TOL = 0.005  # true slip vs target after SETTLE_S
SETTLE_S = 0.2
CMD_TIMEOUT = "60"  # lockstep: seconds the plant waits for a BrakeCmd; a slow guest (or a paused ECU) is no loss
READY_S = 300.0  # a node prints "ready on" within this (a Python start in the guest is slow)
RUN_S = 600.0  # a whole run ends within this
# Random frames, fewer than a socket's default receive buffer holds (278 frames on vcan0):
# however slow a node is, none is dropped, so its counts are exact. Each frame has about a
# 2e-6 chance to look good (see hazards).
CANGEN_FRAMES = 150
FAKE_SEQ = 40000  # WheelSpeed seqs of forged frames: the plant never sends them in a short run
CODEC = dbc.get_codec()
KEY_FILE = Path(os.environ.get("TMPDIR", "/tmp")) / f"abs-bench-vcan-{os.getpid()}.key"  # the nodes' SecOC key
if not KEY_FILE.exists():
    dbc.keygen(KEY_FILE)
BENCH_TX = CODEC.transmitter(dbc.SecOC.from_file(KEY_FILE))  # the bench's commands are authenticated
BIN = Path(sys.executable).parent  # the venv's console scripts


class LogFrame(NamedTuple):
    """One data frame as candump -L, cangen -v or canplayer write it (CAN FD too)."""

    timestamp: float
    arbitration_id: int
    is_extended_id: bool
    data: bytes
    fd: bool = False

    @property
    def key(self) -> tuple[int, bool, bytes]:
        """What identifies a frame on the bus, time aside."""
        return self.arbitration_id, self.is_extended_id, self.data

    def cansend_arg(self) -> str:
        """The frame in cansend's ``ID#DATA`` notation, ``ID##1DATA`` for CAN FD with bit-rate switch."""
        ident = f"{self.arbitration_id:08X}" if self.is_extended_id else f"{self.arbitration_id:03X}"
        return f"{ident}##1{self.data.hex().upper()}" if self.fd else f"{ident}#{self.data.hex().upper()}"


# "(1797181106.791813) vcan0 0B1#B0000000A8610000", CAN FD "... 0B0##1<32 hex digits>";
# cangen -v: "  vcan0  0B1#B0.00.00.00"
_CANDUMP_RE = re.compile(r"\((?P<ts>\d+\.\d+)\) (?P<iface>\S+) (?P<id>[0-9A-F]{3}|[0-9A-F]{8})"
                         r"(?:#|##(?P<fdflags>[0-9A-F]))(?P<data>[0-9A-F]*)")
_CANGEN_RE = re.compile(r"\s*(?P<iface>\S+)\s+(?P<id>[0-9A-F]{3}|[0-9A-F]{8})#(?P<data>[0-9A-F.]*)")


def _frame(match: re.Match[str], timestamp: float) -> LogFrame:
    ident = match["id"]
    fd = match.groupdict().get("fdflags") is not None
    return LogFrame(timestamp, int(ident, 16), len(ident) == 8, bytes.fromhex(match["data"].replace(".", "")), fd)


def parse_candump(text: str) -> list[LogFrame]:
    """Every line of candump -L output as a frame; any other line fails the test."""
    frames = []
    for n, line in enumerate(text.splitlines(), 1):
        assert not line.startswith("DROPCOUNT"), f"candump's socket overflowed, it was too slow: {line}"
        m = _CANDUMP_RE.fullmatch(line.strip())
        assert m is not None and m["iface"] == CHANNEL, f"candump line {n} unreadable: {line!r}"
        frames.append(_frame(m, float(m["ts"])))
    return frames


def parse_cangen(text: str) -> list[LogFrame]:
    """The frames cangen -v says it sent (no time stamps: 0.0)."""
    frames = []
    for line in text.splitlines():
        m = _CANGEN_RE.fullmatch(line)
        assert m is not None, f"cangen -v line unreadable: {line!r}"
        frames.append(_frame(m, 0.0))
    return frames


def cansend(*frames: LogFrame) -> None:
    """Put the frames on vcan0 with cansend, one process each, in order."""
    for f in frames:
        subprocess.run(["cansend", CHANNEL, f.cansend_arg()], check=True, capture_output=True, timeout=60)


def canplay(frames: Sequence[LogFrame], log: Path) -> None:
    """Put the frames on vcan0 in order with one canplayer process (``-t``: at once, 1 ms
    apart): a burst that takes milliseconds, where a cansend each takes seconds in the guest."""
    log.write_text("".join(f"(0.000000) {CHANNEL} {f.cansend_arg()}\n" for f in frames))
    subprocess.run(["canplayer", "-t", "-I", str(log)], check=True, capture_output=True, timeout=60)


def frame(arbitration_id: int, data: bytes) -> LogFrame:
    """A standard data frame to send: CAN FD where the DBC says the message is, or it is longer than 8 bytes."""
    spec = CODEC._by_id.get(arbitration_id)
    return LogFrame(0.0, arbitration_id, False, bytes(data), spec.is_fd if spec is not None else len(data) > 8)


def encoded(f: dbc.Frame) -> LogFrame:
    """A typed frame as our codec puts it on the bus (good CRC)."""
    return frame(*CODEC.encode(f))


def bad_crc(f: LogFrame) -> LogFrame:
    """The frame with its E2E CRC byte wrong (the CRC covers bytes 1..7: any change of byte 0 breaks it)."""
    return f._replace(data=bytes([f.data[0] ^ 0x5A]) + f.data[1:])


def bench_control(command: dbc.BenchCommand, seq: int) -> LogFrame:
    """The bench's BenchControl frame for a lockstep run (what abs-bench run sends)."""
    reason = dbc.BenchReason.RUN_COMPLETE if command is dbc.BenchCommand.STOP else dbc.BenchReason.UNSPECIFIED
    return frame(*BENCH_TX.encode(dbc.BenchControl(command, dbc.BenchMode.LOCKSTEP, seq, 0, reason)))


def command(name: str, module: str) -> list[str]:
    """A console script of the venv (the users' command), else ``python -m module``."""
    script = BIN / name
    return [str(script)] if script.exists() else [sys.executable, "-m", module]


class Candump:
    """``candump -L vcan0`` beside the run, its lines copied into a file.

    candump writes line by line (``stdbuf -oL``) into a pipe that a thread here drains: it
    never waits on a slow file system (the guest's /tmp is 9p), which would fill its socket
    buffer and drop frames (``-d`` reports drops; such a line fails the parse). Marker frames
    sent with cansend tell when candump listens (the first is in) and when it has every
    earlier frame (the last is in); ``frames()`` leaves them out.
    """

    MARK_ID = 0x7FF  # not in the DBC; only ever on the bus while no node runs

    def __init__(self, path: Path) -> None:
        self.path = path
        self._prefix = b"\xab\xbe" + os.urandom(4)
        self._marks = 0
        self._lines: list[str] = []
        self._new = threading.Condition()
        self.proc: subprocess.Popen[str] | None = None

    def __enter__(self) -> Candump:
        self.proc = subprocess.Popen(["stdbuf", "-oL", "candump", "-d", "-L", CHANNEL], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)  # fmt: skip
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()
        self.mark()
        return self

    def __exit__(self, *exc: object) -> None:
        assert self.proc is not None
        try:
            if exc[0] is None:
                self.mark()
        finally:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            self._thread.join(30)

    def _drain(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        with open(self.path, "w") as out:
            for line in self.proc.stdout:
                out.write(line)
                with self._new:
                    self._lines.append(line.rstrip("\n"))
                    self._new.notify_all()

    def lines(self) -> list[str]:
        """What candump has written so far."""
        with self._new:
            return list(self._lines)

    def mark(self, timeout_s: float = 60.0) -> None:
        """Send a marker frame (again each second) until candump has written it."""
        self._marks += 1
        marker = frame(self.MARK_ID, self._prefix + self._marks.to_bytes(2, "little")).cansend_arg()
        deadline = time.monotonic() + timeout_s
        seen = 0
        while time.monotonic() < deadline:
            assert self.proc is not None and self.proc.poll() is None, f"candump exited: {self.lines()[-3:]}"
            cansend(frame(self.MARK_ID, bytes.fromhex(marker.split("#")[1])))
            until = time.monotonic() + 1.0
            with self._new:
                while time.monotonic() < until:
                    if any(ln.endswith(marker) for ln in self._lines[seen:]):
                        return
                    seen = len(self._lines)
                    self._new.wait(until - time.monotonic())
        raise AssertionError(f"candump did not record the marker {marker} within {timeout_s:g} s")

    def _is_marker(self, f: LogFrame) -> bool:
        return f.arbitration_id == self.MARK_ID and f.data.startswith(self._prefix)

    def frames(self) -> list[LogFrame]:
        """Every frame candump recorded but the markers."""
        return [f for f in parse_candump("\n".join(self.lines())) if not self._is_marker(f)]

    def text_without_markers(self) -> str:
        """candump's lines but the markers: a candump -L log of the run alone."""
        lines = self.lines()
        return "".join(ln + "\n" for ln, f in zip(lines, parse_candump("\n".join(lines))) if not self._is_marker(f))


@dataclass
class Node:
    """A process of a run (a node, abs-bench run, cangen), its output in a file."""

    name: str
    proc: subprocess.Popen[bytes]
    out: Path

    @classmethod
    def start(cls, name: str, argv: Sequence[str], out: Path) -> Node:
        with open(out, "wb") as fh:
            return cls(name, subprocess.Popen(list(argv), stdout=fh, stderr=subprocess.STDOUT), out)

    def text(self) -> str:
        """What the process printed so far."""
        return self.out.read_text(errors="replace")

    def wait_ready(self) -> None:
        """Until it printed ``ready on`` (its bus is open); fails if it exits first."""
        deadline = time.monotonic() + READY_S
        while "ready on" not in self.text():
            assert self.proc.poll() is None, f"{self.name} exited at start: {self.text()}"
            assert time.monotonic() < deadline, f"{self.name} not ready within {READY_S:g} s"
            time.sleep(0.05)

    def wait(self, timeout_s: float = RUN_S) -> int:
        """Its exit status; fails after ``timeout_s``."""
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.name} still running after {timeout_s:g} s: {self.text()[-500:]}") from None


@contextlib.contextmanager
def cleanup(nodes: list[Node]) -> Iterator[None]:
    """Kill whatever process is still running when the block ends (a failed fixture)."""
    try:
        yield
    finally:
        for node in nodes:
            if node.proc.poll() is None:
                node.proc.kill()
                node.proc.wait()


def decode_all(frames: Iterable[LogFrame]) -> list[Any]:
    """Our codec's stateless decode of each frame: a typed frame or ``dbc.Rejected``."""
    return [CODEC.decode(f.arbitration_id, f.data, f.is_extended_id) for f in frames]


def of_type(frames: Iterable[LogFrame], kind: type) -> list[Any]:
    """The decoded frames of one message type."""
    return [d for d in decode_all(frames) if isinstance(d, kind)]


def without(frames: Sequence[LogFrame], removed: Iterable[LogFrame]) -> list[LogFrame]:
    """``frames`` less one occurrence of each of ``removed`` (compared by ID and data); every
    removed frame must be there."""
    left = Counter(f.key for f in removed)
    kept = []
    for f in frames:
        if left[f.key] > 0:
            left[f.key] -= 1
        else:
            kept.append(f)
    missing = +left
    assert not missing, f"{sum(missing.values())} sent frames not in the capture, e.g. {next(iter(missing))}"
    return kept


# -- the two runs ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """paper-fig5 (full state feedback, slip -0.02 -> -0.12), ending after 0.5 s."""
    return edited(tmp_path_factory.mktemp("scenario"), "paper-fig5", {'end_time = "5 s"': f'end_time = "{END_TIME}"'})


@pytest.fixture(scope="module")
def sim(scenario: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``abs-bench sim`` of the scenario (in this process: it starts no process of its own)."""
    out = tmp_path_factory.mktemp("sim")
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["sim", "--scenario", str(scenario), "--out", str(out)]) == 0
    return out


@dataclass(frozen=True)
class BenchRun:
    """What the ``bench`` fixture leaves for the tests."""

    out: Path  # abs-bench run's --out
    sim: Path  # abs-bench sim's --out
    status: int
    output: str
    capture: Path  # candump's file
    run_log: str  # candump -L lines of the run, the markers left out
    frames: list[LogFrame]  # the same, parsed


@pytest.fixture(scope="module")
def bench(scenario: Path, request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> BenchRun:
    """``abs-bench run`` on vcan0 in lockstep with candump beside it; the offline sim meanwhile."""
    base = tmp_path_factory.mktemp("bench")
    out, log = base / "run", base / "abs-bench.txt"
    with Candump(base / "candump.log") as dump:
        argv = [*command("abs-bench", "tools.cli"), "run", "--scenario", str(scenario), "--interface", "socketcan",
                "--channel", CHANNEL, "--mode", "lockstep", "--cmd-timeout", CMD_TIMEOUT, "--out", str(out)]  # fmt: skip
        run = Node.start("abs-bench run", argv, log)
        with cleanup([run]):
            sim_dir = request.getfixturevalue("sim")  # overlaps the run: the guest is slow
            status = run.wait()
    return BenchRun(out, sim_dir, status, run.text(), dump.path, dump.text_without_markers(), dump.frames())


@dataclass(frozen=True)
class NoisyRun:
    """What the ``noisy`` fixture leaves for the tests."""

    dir: Path
    ecu_status: int
    plant_status: int
    ecu_text: str
    plant_text: str
    frames: list[LogFrame]  # candump's capture, markers left out
    forged: list[LogFrame]  # what the cansends of corrupted frames put on the bus
    random: list[LogFrame]  # what cangen put on the bus
    nodes: list[LogFrame]  # the capture less the noise and the bench's START and STOP: the nodes' frames
    cangen_status: int

    @property
    def noise(self) -> list[LogFrame]:
        """Every frame put on the bus to be rejected."""
        return [*self.forged, *self.random]

    def record(self, node: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """(columns, metadata) of the ``plant`` or ``ecu`` record."""
        return dbc.read_record(self.dir / f"{node}.f64")


def forged_for_ecu(first_seq: int) -> list[LogFrame]:
    """WheelSpeed frames the ECU must reject: seqs the plant never sends, with a bad CRC; random
    payloads with a bad CRC; a good one cut to 7 bytes."""
    good = [encoded(dbc.WheelSpeed(i & 0xF, dbc.SensorStatus.OK, first_seq + i, 40.0, 500.0)) for i in range(8)]
    ws_id = dbc.frame_id(dbc.WheelSpeed)
    rnd = [bad_crc(frame(ws_id, good_crc(ws_id, os.urandom(CODEC.spec(ws_id).length)))) for _ in range(8)]
    return [*map(bad_crc, good), *rnd, good[0]._replace(data=good[0].data[:7])]


def forged_for_plant() -> list[LogFrame]:
    """BrakeCmd frames the plant must reject: full torque for the periods it is in, bad CRC;
    random payloads with a bad CRC; one of 4 bytes."""
    full = [encoded(dbc.BrakeCmd(i & 0xF, dbc.EcuMode.ABS_ACTIVE, i, 6000.0, dbc.FaultFlag.NONE)) for i in range(2, 10)]
    cmd_id = dbc.frame_id(dbc.BrakeCmd)
    rnd = [bad_crc(frame(cmd_id, good_crc(cmd_id, os.urandom(CODEC.spec(cmd_id).length)))) for _ in range(8)]
    return [*map(bad_crc, full), *rnd, full[0]._replace(data=full[0].data[:4])]


def good_crc(arbitration_id: int, data: bytes) -> bytes:
    """``data`` with the right E2E CRC in byte 0 (a start for ``bad_crc``)."""
    e2e = CODEC.spec(arbitration_id).e2e
    assert e2e is not None
    return bytes([e2e.crc(data)]) + data[1:]


@pytest.fixture(scope="module")
def noisy(scenario: Path, tmp_path_factory: pytest.TempPathFactory) -> NoisyRun:
    """ECU and plant started by hand on vcan0, noise from cangen and cansend while they run.

    About 1 run in 3000 cangen sends a frame no receiver can tell from a good one (see
    ``hazards``); the nodes must survive it, and the run is done once more with new noise.
    """
    run = noisy_run(scenario, tmp_path_factory.mktemp("noisy"))
    if hazards(run.random):
        assert (run.ecu_status, run.plant_status) == (0, 0), run.ecu_text + run.plant_text
        run = noisy_run(scenario, tmp_path_factory.mktemp("noisy"))
    return run


def noisy_run(scenario: Path, d: Path) -> NoisyRun:
    """One run of ``noisy`` in folder ``d``."""
    bus = ["--scenario", str(scenario), "--interface", "socketcan", "--channel", CHANNEL, "--key-file", str(KEY_FILE)]
    before, during = forged_for_ecu(FAKE_SEQ), [*forged_for_plant(), *forged_for_ecu(FAKE_SEQ + 100)]
    cangen = ["cangen", CHANNEL, "-g", "1", "-I", "r", "-L", "r", "-D", "r", "-n", str(CANGEN_FRAMES), "-v"]
    with Candump(d / "candump.log") as dump:
        ecu = Node.start("abs-ecu", [*command("abs-ecu", "ecu.node"), *bus, "--record", str(d / "ecu.f64")], d / "ecu.txt")
        plant = Node.start("abs-plant", [*command("abs-plant", "plant_emulator.node"), *bus, "--mode", "lockstep",
                                         "--wait-start", "--start-timeout", str(RUN_S), "--cmd-timeout", CMD_TIMEOUT,
                                         "--record", str(d / "plant.f64")], d / "plant.txt")  # fmt: skip
        nodes = [ecu, plant]
        with cleanup(nodes):
            ecu.wait_ready()
            plant.wait_ready()
            cansend(*before)  # before START: the ECU's first EcuDiag counts them on any machine
            start = bench_control(dbc.BenchCommand.START, 1)  # made now: its freshness is the send time
            cansend(start)
            _wait_for_wheel_speed(dump, plant)
            # The ECU paused, the plant waits in its loop for a BrakeCmd (lockstep): it reads all
            # of these, however fast the machine. cangen comes after: a fast run may end first.
            # A short pause: a BrakeCmd the ECU stamped just before it stopped must still be fresh
            # (SecOC: within 1 s) when it goes out after SIGCONT.
            ecu.proc.send_signal(signal.SIGSTOP)
            try:
                canplay(during, d / "during.log")
            finally:
                ecu.proc.send_signal(signal.SIGCONT)
            gen = Node.start("cangen", cangen, d / "cangen.txt")
            nodes.append(gen)
            cangen_status = gen.wait()
            plant_status = plant.wait()
            stop = bench_control(dbc.BenchCommand.STOP, 2)  # made now: its SecOC freshness is the send time
            cansend(stop)  # after all the noise: the ECU has counted every frame
            ecu_status = ecu.wait()
    random = parse_cangen(gen.text())
    frames = dump.frames()
    forged = [*before, *during]
    return NoisyRun(d, ecu_status, plant_status, ecu.text(), plant.text(), frames, forged, random,
                    without(frames, [*forged, *random, start, stop]), cangen_status)  # fmt: skip


def _wait_for_wheel_speed(dump: Candump, plant: Node) -> None:
    """Until candump has seen a good WheelSpeed: the plant is in its loop."""
    deadline = time.monotonic() + RUN_S
    while not any(isinstance(d, dbc.WheelSpeed) for d in decode_all(parse_candump("\n".join(dump.lines())))):
        assert plant.proc.poll() is None or "periods" in plant.text(), f"abs-plant exited: {plant.text()}"
        assert time.monotonic() < deadline, "no WheelSpeed on the bus after START"
        time.sleep(0.01)


# -- abs-bench run beside candump -------------------------------------------------------------


def test_bench_run_on_vcan0_gives_the_offline_trace(bench: BenchRun) -> None:
    assert bench.status == 0, bench.output
    sim, run = read_csv(bench.sim / "trace.csv"), read_csv(bench.out / "trace.csv")
    assert list(run) == list(sim) and len(run["t_s"]) == len(sim["t_s"]) == PERIODS
    for col in sim:
        np.testing.assert_allclose(run[col], sim[col], atol=1e-6, rtol=0, err_msg=col)


def test_bench_run_used_socketcan_and_both_nodes_ended_well(bench: BenchRun) -> None:
    summary = json.loads((bench.out / "summary.json").read_text())
    assert summary["transport"]["interface"] == "socketcan" and summary["transport"]["channel"] == CHANNEL
    assert summary["node_status"] == {"abs-plant": 0, "abs-ecu": 0}, summary["notes"]


def test_candump_capture_reads_and_decodes_with_the_dbc(bench: BenchRun) -> None:
    # python-can's reader of candump logs reads candump -L output as our parser does
    mine = parse_candump(bench.capture.read_text())
    theirs = [LogFrame(m.timestamp, m.arbitration_id, m.is_extended_id, bytes(m.data))
              for m in can.LogReader(str(bench.capture))]  # fmt: skip
    assert [f.key for f in theirs] == [f.key for f in mine]
    np.testing.assert_allclose([f.timestamp for f in theirs], [f.timestamp for f in mine], atol=1e-6, rtol=0)
    # every frame is a DBC message, decoded by cantools (strict) and by our codec alike
    frames = bench.frames
    db = cantools.database.load_file(str(dbc.DBC_PATH), strict=True)
    uds = {dbc.frame_id(dbc.UdsRequest), dbc.frame_id(dbc.UdsResponse)}  # no tester in this run
    assert {f.arbitration_id for f in frames} == {m.frame_id for m in db.messages} - uds  # all seven, nothing else
    assert not any(f.is_extended_id or len(f.data) != CODEC.spec(f.arbitration_id).length
                   or f.fd != CODEC.spec(f.arbitration_id).is_fd for f in frames)  # fmt: skip
    ours = decode_all(frames)
    assert not [d for d in ours if isinstance(d, dbc.Rejected)]  # every CRC good, every value in range
    for f, d in zip(frames, ours):
        signals = db.decode_message(f.arbitration_id, f.data, decode_choices=False)
        if isinstance(d, (dbc.WheelSpeed, dbc.BrakeCmd, dbc.VehicleSpeedRef)):
            name = type(d).__name__
            assert (signals[f"{name}_Seq"], signals[f"{name}_Counter"]) == (d.seq, d.counter), f
        elif isinstance(d, dbc.BenchControl):
            assert (signals["BenchCommand"], signals["BenchMode"]) == (int(d.bench_command), int(d.bench_mode))


def test_every_wheel_speed_is_answered_by_one_brake_cmd_in_order(bench: BenchRun) -> None:
    # Bus order is the time stamps' (taken once per frame, as it enters the stack), not the
    # order candump read them in: two frames of two senders may reach its socket swapped.
    on_bus = sorted(bench.frames, key=lambda f: f.timestamp)  # stable: one sender's frames keep their order
    decoded = [d for d in decode_all(on_bus) if isinstance(d, (dbc.WheelSpeed, dbc.BrakeCmd))]
    ws = [d.seq for d in decoded if isinstance(d, dbc.WheelSpeed)]
    assert ws == list(range(PERIODS))
    # lockstep: WheelSpeed k, its BrakeCmd k, then WheelSpeed k + 1
    assert [(type(d).__name__, d.seq) for d in decoded] == [(n, k) for k in range(PERIODS) for n in ("WheelSpeed", "BrakeCmd")]


def test_candump_and_the_bench_capture_hold_the_same_frames(bench: BenchRun) -> None:
    theirs = [LogFrame(m.timestamp, m.arbitration_id, m.is_extended_id, bytes(m.data))
              for m in can.LogReader(str(bench.out / "capture.log"))]  # fmt: skip
    # Two sockets may see frames of two senders in a different order, never different frames.
    assert Counter(f.key for f in theirs) == Counter(f.key for f in bench.frames)


def test_slip_target_is_reached(bench: BenchRun) -> None:
    plant, _ = dbc.read_record(bench.out / "plant.f64")
    ecu, _ = dbc.read_record(bench.out / "ecu.f64")
    assert len(plant["seq"]) == len(ecu["seq"]) == PERIODS and np.array_equal(plant["seq"], ecu["seq"])
    settled = plant["t_s"] > SETTLE_S
    target = ecu["slip_target"][settled]
    assert np.all(target == -0.12)  # the scenario's target
    err = np.abs(plant["slip"][settled] - target)
    assert err.max() < SLIP_TOL, f"true slip off its target by {err.max():.4f} after {SETTLE_S} s"
    assert abs(plant["slip"][0] - target[0]) > 10 * SLIP_TOL  # it started far from it


# -- canplayer ---------------------------------------------------------------------------------


def test_canplayer_replay_decodes_equal_to_the_original(bench: BenchRun, tmp_path: Path) -> None:
    original = tmp_path / "run.log"
    original.write_text(bench.run_log)
    with Candump(tmp_path / "replay.log") as dump:
        # At the original pace (not -t): candump has kept up with it once already.
        subprocess.run(["canplayer", "-I", str(original), f"{CHANNEL}={CHANNEL}"], check=True,
                       capture_output=True, timeout=RUN_S)  # fmt: skip
    replay = dump.frames()
    assert [f.key for f in replay] == [f.key for f in bench.frames]
    assert all(b.timestamp >= a.timestamp for a, b in zip(replay, replay[1:]))
    db = cantools.database.load_file(str(dbc.DBC_PATH), strict=True)
    for a, b in zip(bench.frames, replay):
        assert db.decode_message(b.arbitration_id, b.data) == db.decode_message(a.arbitration_id, a.data)
    assert decode_all(replay) == decode_all(bench.frames)


# -- noise: cangen and cansend on the nodes' bus -----------------------------------------------


def hazards(noise: Iterable[LogFrame]) -> list[LogFrame]:
    """Noise frames a correct receiver cannot tell from good ones: a good E2E CRC (1 in 256 of
    random 8-byte frames) on a message a node reads, or a BenchControl (no E2E) in range."""
    read = {CODEC.spec(t).frame_id for t in (dbc.WheelSpeed, dbc.VehicleSpeedRef, dbc.BrakeCmd, dbc.BenchControl)}
    out = []
    for f in noise:
        if f.is_extended_id or f.arbitration_id not in read:
            continue
        d = CODEC.decode(f.arbitration_id, f.data)
        if not isinstance(d, dbc.Rejected):
            out.append(f)
        elif d.reason is dbc.Rejection.OUT_OF_RANGE and CODEC.spec(f.arbitration_id).e2e is not None:
            out.append(f)  # its CRC passed: the receiver's counter state moves
    return out


def expected_rejections(noise: Iterable[LogFrame], reads: Sequence[type]) -> Counter[str]:
    """What a node that reads ``reads`` must reject of the noise, by reason."""
    read = {CODEC.spec(t).frame_id for t in reads}
    known = {s.frame_id for s in CODEC.specs}
    counts: Counter[str] = Counter()
    for f in noise:
        if f.is_extended_id or f.arbitration_id not in known:
            counts[dbc.Rejection.UNKNOWN_ID.name] += 1
        elif f.arbitration_id in read:
            d = CODEC.decode(f.arbitration_id, f.data)
            assert isinstance(d, dbc.Rejected), f"not noise: {f}"
            counts[d.reason.name] += 1
    return counts


@pytest.fixture(scope="module")
def clean_noise(noisy: NoisyRun) -> NoisyRun:
    """The noisy run, for checks that hold only if no noise frame could pass as good."""
    assert noisy.cangen_status == 0, (noisy.dir / "cangen.txt").read_text()[-500:]
    assert not hazards(noisy.forged)  # the test's own frames are all bad
    bad = hazards(noisy.random)
    if bad:  # twice in a row: about 1 in 10 million
        pytest.xfail(f"cangen sent {len(bad)} frame(s) that look good, e.g. {bad[0].cansend_arg()}")
    return noisy


def test_noise_does_not_stop_the_nodes(noisy: NoisyRun) -> None:
    assert noisy.cangen_status == 0, (noisy.dir / "cangen.txt").read_text()[-500:]
    assert noisy.plant_status == 0 and "Traceback" not in noisy.plant_text, noisy.plant_text
    assert noisy.ecu_status == 0 and "Traceback" not in noisy.ecu_text, noisy.ecu_text
    assert len(parse_cangen((noisy.dir / "cangen.txt").read_text())) == CANGEN_FRAMES


def test_noise_changes_no_number(clean_noise: NoisyRun, sim: Path) -> None:
    plant, meta = clean_noise.record("plant")
    assert meta["periods"] == PERIODS and meta["lost"] == 0 and meta["fallback_periods"] == 0, meta
    assert np.all(plant["cmd_received"] == 1.0)
    trace = read_csv(sim / "trace.csv")
    for col in ("v_mps", "omega_w_radps", "slip", "brake_torque_cmd_nm", "brake_torque_nm", "distance_m"):
        np.testing.assert_allclose(plant[col], trace[col], atol=1e-6, rtol=0, err_msg=col)


def test_noise_gets_no_answer(clean_noise: NoisyRun) -> None:
    nodes = clean_noise.nodes
    assert not [d for d in decode_all(nodes) if isinstance(d, dbc.Rejected)]  # the nodes' frames all good
    ws = [d.seq for d in of_type(nodes, dbc.WheelSpeed)]
    cmds = [d.seq for d in of_type(nodes, dbc.BrakeCmd)]
    assert ws == list(range(PERIODS))
    assert sorted(cmds) == ws  # one answer each, none for a forged seq (>= FAKE_SEQ)


def test_ecu_counts_every_rejected_frame(clean_noise: NoisyRun) -> None:
    _, meta = clean_noise.record("ecu")
    expected = expected_rejections(clean_noise.noise, (dbc.WheelSpeed, dbc.VehicleSpeedRef, dbc.BenchControl))
    assert expected["BAD_CRC"] >= 32 and expected["WRONG_DLC"] >= 2 and expected["UNKNOWN_ID"] > CANGEN_FRAMES // 2
    assert meta["rejections"] == dict(expected) and meta["handled"] == PERIODS
    # ... and says so on the bus: its EcuDiag counts (8 bits, wrapping; not here) never fall
    diags = of_type(clean_noise.nodes, dbc.EcuDiag)
    assert len(diags) >= PERIODS // 10
    assert diags[0].rej_bad_crc >= 16 and diags[0].rej_wrong_dlc >= 1  # the frames forged before START
    bad_crc = [d.rej_bad_crc for d in diags]
    assert bad_crc == sorted(bad_crc) and bad_crc[-1] <= expected["BAD_CRC"] < 256
    assert diags[-1].rej_unknown_id <= expected["UNKNOWN_ID"] < 256


def test_plant_counts_the_forged_commands(clean_noise: NoisyRun) -> None:
    _, meta = clean_noise.record("plant")
    reads = (dbc.BrakeCmd, dbc.BenchControl)
    forged = expected_rejections(clean_noise.forged, reads)  # all read while the plant waited
    assert forged == {"BAD_CRC": 16, "WRONG_DLC": 1}
    every = expected_rejections(clean_noise.noise, reads)  # cangen's: those before the run's end
    counted = Counter(meta["rejections"])
    assert all(forged[r] <= counted[r] <= every[r] for r in {*every, *counted}), (counted, forged, every)
    assert meta["unknown_ids"] <= every["UNKNOWN_ID"]
