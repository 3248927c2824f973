"""The ECU node's I/O shell: ``ecu.bus_node.EcuNode`` driven over a ``can.BusABC``.

It blocks in the bus's receive (``dbc.FrameIO``: the raw socket on socketcan, python-can
elsewhere), then reads whatever else is queued (up to ``DRAIN_MAX``) and hands it all to
the node at once with the time it was read (the node answers only the newest WheelSpeed:
an overloaded ECU catches up instead of working through a backlog), sends what the node
answers and then tells the node when the answer went out. No frame for the node's
``timeout_s`` is a timeout. Rows go to the node's record file (``record_to``) or, without
one, to ``rows`` in memory.

Diagnostics never run here: after each batch, once its answer is out, the shell publishes
the node's state on the diagnostic board (``board``, ``ecu.diag_board``) for the UDS
server in the diagnostic task (``ecu.diag_task``), a process the loop preempts; the
loop's own connection refuses the diagnostic frames.
"""

from __future__ import annotations

import time
from pathlib import Path

import can

import dbc
from dbc import FrameIO

from . import record
from .bus_node import EcuNode
from .diag_board import DiagBoard

DRAIN_MAX = 256  # frames read in one go; a backlog longer than that is taken in several
SIGNAL_BATCHES = 64  # a busy loop runs pending signal handlers this often (dbc.run_signal_handlers)


class EcuShell:
    """``run`` handles frames until BenchControl STOP, ``stop_requested`` (a signal) or idleness."""

    def __init__(self, node: EcuNode, bus: can.BusABC, board: DiagBoard | None = None) -> None:
        self.node, self.bus, self.board = node, bus, board
        self.io = FrameIO(bus)  # on socketcan, the bus's raw socket (dbc/rawcan.py)
        self.recorder: dbc.RowRecorder | None = None
        self.rows: list[list[float]] = []  # kept in memory when there is no recorder (tests)
        self.wall_us = dbc.freshness_clock(node.secoc)  # read here for the node, which reads no clock

    @property
    def stop_requested(self) -> bool:
        return self.node.stop_requested

    @stop_requested.setter
    def stop_requested(self, value: bool) -> None:
        self.node.stop_requested = value

    def handle(self, frames: list[dbc.CanFrame], now_s: float | None = None) -> bool:
        """Frames read together at ``now_s`` (``perf_counter``; read here when not given): the
        node's answer sent, its row recorded; True for an answered WheelSpeed."""
        node, wall, board = self.node, self.wall_us, self.board
        reaction = node.receive_batch(frames, time.perf_counter() if now_s is None else now_s, wall())
        if reaction.frames:
            self.io.send_all(reaction.frames)
        row = reaction.row
        if row is not None:
            node.answered(time.perf_counter(), wall())
            (self.recorder.append if self.recorder is not None else self.rows.append)(row)
        if board is not None:
            board.publish_node(node)
        return row is not None

    def run(self, max_idle_s: float | None = None) -> None:
        """Handle frames until STOP, a signal, or ``max_idle_s`` without any frame."""
        node, io, board = self.node, self.io, self.board
        timeout_s = node.timeout_s
        # One clock for the loop and the node (inside the TCG guest, HPET, a read costs 6 us).
        clock = time.perf_counter
        last_s = idle_since = clock()
        batches = 0
        while not node.stop_requested:
            f = io.recv(max(0.0, last_s + timeout_s - clock()))
            now = clock()
            if f is not None:
                batch = [f]
                while len(batch) < DRAIN_MAX and (g := io.recv(0.0)) is not None:
                    batch.append(g)
                self.handle(batch, now)
                last_s = idle_since = now
                batches += 1
                if batches % SIGNAL_BATCHES == 0:
                    dbc.run_signal_handlers()
                continue
            dbc.run_signal_handlers()  # a Ctrl-C that came while the compiled loop computed
            if now - last_s >= timeout_s:
                io.send_all(node.timeout(now))
                if board is not None:
                    board.publish_node(node)
                last_s = now
                if max_idle_s is not None and now - idle_since > max_idle_s:
                    break

    def record_to(self, path: Path) -> None:
        """Append the node's row of every period to ``path`` (``dbc.RowRecorder``)."""
        self.recorder = rec = dbc.RowRecorder(path, dbc.record.names(record.COLUMNS))
        # A new DTC is written at once, as an ECU writes its fault memory to non-volatile memory.
        self.node.memory.on_new = lambda mem: rec.update_meta(fault_memory=mem.as_dict())

    def close_record(self) -> None:
        if self.recorder is not None:
            self.recorder.close(**self.node.counters())
