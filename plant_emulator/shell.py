"""The plant node's I/O shell: ``plant_emulator.bus_node.PlantNode`` driven over a
``can.BusABC`` in one of two timing modes, and the soak.

* ``lockstep``: period k is integrated only after BrakeCmd k arrives; no answer within
  ``cmd_timeout_s`` counts as a loss. As fast as the bus allows, the same result on any
  machine (and the same trace as ``abs-bench sim``).
* ``realtime``: period k's frames go out at t0 + k T on the monotonic clock (sleep, then
  spin for the last ``SPIN_S``), made ahead during the previous wait, so the frames' timing
  does not depend on how long the computing takes; at the boundary the newest command is
  taken (``PlantNode.command``), reading what is queued first, even when behind. The
  frames made ahead carry their send time as SecOC freshness (``send_us``), so their age
  at the ECU is measured from when they went out.
"""

from __future__ import annotations

import time
from pathlib import Path

import can

import dbc
from dbc import CanFrame, FrameIO

from . import record
from .bus_node import PlantCounters, PlantNode

SOAK_PAUSE_PERIODS = 30  # silence between the stops of a soak: longer than the ECU's timeout
SPIN_S = 200e-6  # the last 200 us before a deadline are spun, not slept (sleep overshoots)


class PlantShell:
    """``run`` drives the node period after period until the stop, the end time or STOP."""

    def __init__(self, node: PlantNode, bus: can.BusABC, *, cmd_timeout_s: float = 1.0) -> None:
        self.node, self.bus, self.cmd_timeout_s = node, bus, cmd_timeout_s
        self.io = FrameIO(bus)  # on socketcan, the bus's raw socket (dbc/rawcan.py)
        self.recorder: dbc.RowRecorder | None = None
        self.rows: list[list[float]] = []  # kept in memory when there is no recorder (tests)
        self.wall_us, self.stops = dbc.freshness_clock(node.secoc), 0  # the node reads no clock: we do

    def wait_start(self, timeout_s: float) -> bool:
        """Wait for BenchControl START (the bench's go); False on STOP or timeout."""
        node, deadline = self.node, time.monotonic() + timeout_s
        while not node.started and not node.stop_requested and (left := deadline - time.monotonic()) > 0:
            if (f := self.io.recv(min(left, 0.1))) is not None:
                node.receive(f, self.wall_us())
        return node.started and not node.stop_requested

    def _await(self, seq: int, deadline: float, drain: bool) -> None:
        """Receive (blocking, no polling) until the answer to ``seq`` or the deadline; with
        ``drain``, then read what is queued, so that a node behind its clock takes the newest."""
        node, io = self.node, self.io
        while not node.stop_requested and node.answer(seq) is None and (left := deadline - time.monotonic()) > 0:
            if (f := io.recv(left)) is not None:
                node.receive(f, self.wall_us())
        while drain and not node.stop_requested and (f := io.recv(0.0)) is not None:
            node.receive(f, self.wall_us())

    def _sleep_until(self, t: float) -> None:
        if (left := t - time.monotonic()) > SPIN_S:
            time.sleep(left - SPIN_S)
        while time.monotonic() < t:
            pass

    def _stop(self, realtime: bool, base: int) -> None:
        """One stop, its periods numbered on the bus from ``base``."""
        node, io = self.node, self.io
        period_s = node.cfg.period_s
        node.begin()
        t0 = time.monotonic()  # the clock starts with the first frames made
        w0_us, t_us = dbc.wall_clock_us(), int(period_s * 1e6)
        ahead: tuple[int, list[CanFrame]] = node.period(0, base, w0_us) if realtime else (0, [])
        for k in range(node.n_max):
            if node.stop_requested:
                return
            if realtime:
                self._sleep_until(t0 + k * period_s)
                seq, frames = ahead
                io.send_all(frames)
                deadline = t0 + (k + 1) * period_s
                self._await(seq, deadline, drain=True)
                cmd, late = node.command(seq, behind=time.monotonic() > deadline + period_s)
            else:
                seq, frames = node.period(k, base + k, dbc.wall_clock_us())
                io.send_all(frames)
                self._await(seq, time.monotonic() + node.wait_s(self.cmd_timeout_s), drain=False)
                cmd, late = node.command(seq)
            end = node.end_period(k, seq, cmd, late)
            (self.recorder.append if self.recorder is not None else self.rows.append)(end.row)
            io.send_all(end.frames)
            if not end.running:
                return
            if realtime and k + 1 < node.n_max:
                ahead = node.period(k + 1, base + k + 1, w0_us + (k + 1) * t_us)

    def run(self, realtime: bool, soak_s: float | None = None) -> PlantCounters:
        """The stop; with ``soak_s``, stop after stop until that much wall time has passed, each
        after ``SOAK_PAUSE_PERIODS`` of silence (the ECU times out and starts afresh), the
        sequence number running on, so that the capture of a soak is one unbroken sequence."""
        node, t_end = self.node, None if soak_s is None else time.monotonic() + soak_s
        while True:
            self._stop(realtime, node.counters.periods)
            self.stops += 1
            if t_end is None or node.stop_requested or time.monotonic() >= t_end:
                return node.counters
            pause_until = time.monotonic() + SOAK_PAUSE_PERIODS * node.cfg.period_s
            while (left := pause_until - time.monotonic()) > 0 and not node.stop_requested:
                if (f := self.io.recv(left)) is not None:
                    node.receive(f, self.wall_us())

    def record_to(self, path: Path) -> None:
        """Append the ground truth of every period to ``path`` as it is computed."""
        self.recorder = dbc.RowRecorder(path, dbc.record.names(record.COLUMNS))

    def close_record(self) -> None:
        if self.recorder is not None:
            self.recorder.close(**self.node.summary())

