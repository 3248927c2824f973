"""(a)-(c): one driver and one measurement method for every peer that answers WheelSpeed.

The driver (this process, on its own bus connection) sends one period's frames,
``VehicleSpeedRef`` then ``WheelSpeed`` with seq k (encoded with ``dbc.get_codec()``,
counters ``k & 0xF``, values from an offline run of the scenario), waits until it has
received the answer with seq k (or ``answer_timeout_s``), pauses ``pause_s`` (1 ms), and
sends period k + 1. Closed loop, so frames never queue up behind a slow peer, and every
peer gets the same traffic whatever its speed. Its connection receives only the answers
(a receive filter on BrakeCmd's identifier: in the kernel on socketcan, in the hub's
process on the hub), so other traffic on the bus, such as a UDS tester's in the ``uds``
stage, does not wake it and take CPU time from the peer it measures.

The reaction time is measured by a separate sniffing connection (``sniffer``: candump
itself on socketcan, python-can's ``Capture`` on the hub; a candump .log either way): the
receive time of the answer minus that of the WheelSpeed it answers, both stamped as
candump stamps them (on socketcan the kernel's receive timestamp; on the remote hub the
hub's own time.time() when the frame entered its bus, which every client receives).
Answers are paired by the 16-bit seq in bytes 2..3, where WheelSpeed_Seq and
BrakeCmd_Seq both sit, and which the floor's raw echo carries back unchanged: one pairing
for the three peers, none of which needs a valid CRC. Every answer goes out under BrakeCmd's identifier, the floor's too, so
all three have the same priority. The first ``warmup`` periods are sent but not counted.

The suite runs the peers in rounds (floor, naive, ECU, floor, naive, ECU, ...), each peer
process started afresh per round, and pools each peer's rounds (``RoundTrip.merge``): on
a shared machine the load drifts over a minute, and rounds spread every peer over the
same stretch of it, so the ratios compare like with like.

Before the first period the driver sends BenchControl START with mode LOCKSTEP, as
``abs-bench run --mode lockstep`` does: a closed-loop driver is a lockstep one (the next
period waits for the answer), so the ECU's wall-clock WheelSpeed timeout (10 ms) is off,
and a slow peer (inside the TCG guest a period takes ~20 ms) is not pushed into FALLBACK.
Its answer path is the same in either mode. The floor and the echo ignore the frame.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

import dbc
from tools.rig.session import NodeProcess
from tools.analysis.capture_log import match_answers, read_capture
from tools.analysis.timing import ReactionStats
from tools.rig.transport import Transport

from .inputs import OfflineInputs
from .sniffer import Sniffer, open_sniffer

REQUEST_ID = dbc.frame_id(dbc.WheelSpeed)
ANSWER_ID = dbc.frame_id(dbc.BrakeCmd)  # the ECU's answer, and the ID the floor and the echo answer under
PAUSE_S = 1e-3
WARMUP = 50
SETTLE_S = 0.2  # after the last answer, before the sniffer stops: its last frames arrive


def seq_of_columns(data: np.ndarray) -> np.ndarray:
    """``seq_of`` for a capture's payload columns (one row a frame)."""
    return data[:, 2].astype(np.int64) | (data[:, 3].astype(np.int64) << 8)


def seq_of(data: bytes | bytearray) -> int:
    """The 16-bit seq in bytes 2..3 (Intel), as WheelSpeed_Seq and BrakeCmd_Seq carry it."""
    return data[2] | (data[3] << 8)


@dataclass(frozen=True)
class Pairs:
    """Requests paired with their first answer, from one sniffer's capture [us]."""

    requests: int
    answered: int
    extra_answers: int  # answers beyond the first for one request
    unknown_answers: int  # answers to a seq not requested (or already superseded)
    reaction_us: np.ndarray  # per answered request, in order
    request_t_us: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))  # their receive times

    @property
    def unanswered(self) -> int:
        return self.requests - self.answered


def pair_by_seq(t_us: np.ndarray, ids: np.ndarray, seq: np.ndarray, *, skip: int = 0,
                request_id: int = REQUEST_ID, answer_id: int = ANSWER_ID) -> Pairs:  # fmt: skip
    """Pair each request with its first answer, by the bench's one pairing rule
    (``tools.analysis.capture_log.match_answers``: an answer answers the newest request of
    its seq). Frames are in receive order; no CRC is needed (the floor's echo has none).
    The first ``skip`` requests (the warm-up) are paired but not counted."""
    ids = np.asarray(ids)
    req_pos = np.flatnonzero(ids == request_id)
    ans_pos = np.flatnonzero(ids == answer_id)
    seq = np.asarray(seq, dtype=np.int64)
    answers = match_answers(req_pos, seq[req_pos], ans_pos, seq[ans_pos], len(ids))
    known = answers >= 0
    first_answer = np.full(len(req_pos), -1, dtype=np.int64)
    answered_reqs, first = np.unique(answers[known], return_index=True)  # answers are in receive order
    first_answer[answered_reqs] = ans_pos[known][first]
    req, ans = req_pos[skip:], first_answer[skip:]
    ok = ans >= 0
    reaction = (np.asarray(t_us)[ans[ok]] - np.asarray(t_us)[req[ok]]).astype(np.float64)
    extra = int(np.count_nonzero(known)) - len(answered_reqs)
    return Pairs(len(req), int(ok.sum()), extra, int(np.count_nonzero(~known)), reaction, np.asarray(t_us)[req[ok]])


def request_frames(inputs: OfflineInputs, n: int) -> list[tuple[dbc.VehicleSpeedRef, dbc.WheelSpeed]]:
    """Periods 0..n-1 as typed (VehicleSpeedRef, WheelSpeed) frames, the run's inputs cycled."""
    out = []
    m = len(inputs)
    for k in range(n):
        j = k % m
        seq, ctr = k & 0xFFFF, k & 0xF
        status = dbc.SensorStatus.OK if inputs.sensor_ok[j] else dbc.SensorStatus.DROPOUT
        vsr = dbc.VehicleSpeedRef(ctr, dbc.RefSensorStatus.OK, seq, float(inputs.v_ref_mps[j]))
        ws = dbc.WheelSpeed(ctr, status, seq, float(inputs.omega_w_radps[j]), float(inputs.brake_demand_nm[j]))
        out.append((vsr, ws))
    return out


def request_messages(inputs: OfflineInputs, n: int) -> list[tuple[can.Message, can.Message]]:
    """Periods 0..n-1 as (VehicleSpeedRef, WheelSpeed) messages, made ahead (no SecOC)."""
    codec = dbc.get_codec()
    return [(dbc.to_message(*codec.encode(vsr)), dbc.to_message(*codec.encode(ws)))
            for vsr, ws in request_frames(inputs, n)]  # fmt: skip


@dataclass(frozen=True)
class DriveStats:
    sent: int
    timeouts: int  # periods whose answer the driver did not see in time
    wall_s: float


def start_message() -> can.Message:
    """BenchControl START, mode LOCKSTEP (see the module doc)."""
    frame = dbc.BenchControl(dbc.BenchCommand.START, dbc.BenchMode.LOCKSTEP, 1, 0)
    return dbc.to_message(*dbc.get_codec().encode(frame))


def drive(bus: can.BusABC, periods: Sequence[tuple[can.Message, can.Message]], *, pause_s: float = PAUSE_S,
          answer_timeout_s: float = 1.0, start: Callable[[], can.Message] = start_message) -> DriveStats:  # fmt: skip
    """Send START, then each period, wait for its answer, pause; see the module doc.
    ``periods`` is a list made ahead, or a sequence that makes each period as it is taken
    (``secured.SecuredPeriods``: SecOC's freshness is the send time); ``start`` makes START."""
    timeouts = 0
    t0 = time.perf_counter()
    bus.send(start())
    time.sleep(pause_s)
    for vsr, ws in periods:
        want = seq_of(ws.data)
        bus.send(vsr)
        bus.send(ws)
        deadline = time.monotonic() + answer_timeout_s
        while True:
            left = deadline - time.monotonic()
            m = bus.recv(left) if left > 0 else None
            if m is None:
                timeouts += 1
                break
            if m.arbitration_id == ANSWER_ID and len(m.data) >= 4 and seq_of(m.data) == want:
                break
        time.sleep(pause_s)
    return DriveStats(len(periods), timeouts, time.perf_counter() - t0)


@dataclass
class RoundTrip:
    """One peer's measurement (one round, or several merged): its reaction-time distribution
    and the counts behind it."""

    peer: str
    what: str
    frames: int
    stats: ReactionStats
    requests: int
    answered: int
    unanswered: int
    extra_answers: int
    unknown_answers: int
    driver_timeouts: int
    wall_s: float  # driving, all rounds
    start_s: float  # the peer process's start until it said ready (the slowest round)
    captures: list[str]
    rounds: int = 1
    notes: list[str] = field(default_factory=list)
    reaction_us: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data (the per-period times stay in the captures)."""
        d = asdict(self)
        del d["reaction_us"]
        return d

    @classmethod
    def merge(cls, parts: list[RoundTrip]) -> RoundTrip:
        """Rounds of one peer as one measurement: the reaction times pooled, counts summed."""
        reaction = np.concatenate([p.reaction_us for p in parts])
        first = parts[0]
        return cls(first.peer, first.what, sum(p.frames for p in parts), ReactionStats.of(reaction),
                   *(sum(getattr(p, f) for p in parts) for f in ("requests", "answered", "unanswered", "extra_answers",
                                                               "unknown_answers", "driver_timeouts", "wall_s")),
                   max(p.start_s for p in parts), [c for p in parts for c in p.captures], len(parts),
                   [n for p in parts for n in p.notes], reaction)  # fmt: skip


def measure_peer(peer: str, what: str, argv: list[str], transport: Transport,
                 periods: Sequence[tuple[can.Message, can.Message]], out: Path, *, warmup: int = WARMUP,
                 ready_timeout_s: float = 120.0, tag: str = "", beside: list[str] | None = None,
                 start: Callable[[], can.Message] = start_message) -> RoundTrip:  # fmt: skip
    """Start the peer process, sniff, drive ``periods``, stop; pair and summarise.
    Files: ``out/<peer><tag>.log`` (the capture) and ``.txt`` (the peer's output). With
    ``beside``, that process (e.g. a UDS tester) runs while the driver drives, its output
    in ``out/<peer><tag>-beside.txt``. ``start`` makes the BenchControl START (see ``drive``)."""
    out.mkdir(parents=True, exist_ok=True)
    node = NodeProcess(peer, argv, out / f"{peer}{tag}.txt")
    other = None if beside is None else NodeProcess(f"{peer} beside", beside, out / f"{peer}{tag}-beside.txt")
    capture: Sniffer | None = None
    bus: can.BusABC | None = None
    notes: list[str] = []
    path = out / f"{peer}{tag}.log"
    try:
        t_start = time.perf_counter()
        node.start()
        node.wait_ready(ready_timeout_s)
        start_s = time.perf_counter() - t_start
        if other is not None:
            other.start().wait_ready(ready_timeout_s)
        capture = open_sniffer(path, transport)
        bus = can.Bus(**transport.bus_kwargs(), can_filters=dbc.bus.passing_only(ANSWER_ID))
        stats = drive(bus, periods, start=start)
        time.sleep(SETTLE_S)
    finally:
        if bus is not None:
            bus.shutdown()
        if capture is not None:
            capture.stop()
        if other is not None and other.proc is not None:
            other.stop()
        status = node.stop()
    if status not in (0, -15):
        notes.append(f"{peer} exited with status {status}: {node.last_line()}")
    cap = read_capture(path)
    pairs = pair_by_seq(cap.t_us, cap.arbitration_id, seq_of_columns(cap.data), skip=warmup)
    return RoundTrip(peer, what, len(periods) - warmup, ReactionStats.of(pairs.reaction_us), pairs.requests, pairs.answered,
                     pairs.unanswered, pairs.extra_answers, pairs.unknown_answers, stats.timeouts, stats.wall_s,
                     start_s, [str(path)], 1, notes, pairs.reaction_us)  # fmt: skip
