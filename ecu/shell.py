"""The ECU node's I/O shell: ``ecu.bus_node.EcuNode`` driven over a ``can.BusABC``.

It blocks in the bus's receive (``dbc.FrameIO``: the raw socket on socketcan, python-can
elsewhere), then reads whatever else is queued (up to ``DRAIN_MAX``) and hands it all to
the node at once with the time it was read (the node answers only the newest WheelSpeed:
an overloaded ECU catches up instead of working through a backlog), sends what the node
answers and then tells the node when the answer went out. No frame for the node's
``timeout_s`` is a timeout (a tester's UdsRequest frames do not count). Rows go to the
node's record file (``record_to``) or, without one, to ``rows`` in memory.

Diagnostics (``ecu.uds``) never delay the control path: their ISO-TP frames are only
queued on receipt, and the UDS server runs right after a BrakeCmd went out (the next
WheelSpeed is a period away) or, when no WheelSpeed is answered, every ``UDS_IDLE_S``
(far inside the tester's P2 of 50 ms; not every period, which would put it exactly where
the next WheelSpeed of a slow loop arrives).
"""

from __future__ import annotations

import time
from pathlib import Path

import can

import dbc
from dbc import FrameIO

from . import record
from .bus_node import EcuNode

DRAIN_MAX = 256  # frames read in one go; a backlog longer than that is taken in several
UDS_IDLE_S = 5e-3  # the UDS server's interval while no WheelSpeed is answered


class EcuShell:
    """``run`` handles frames until BenchControl STOP, ``stop_requested`` (a signal) or idleness."""

    def __init__(self, node: EcuNode, bus: can.BusABC) -> None:
        self.node, self.bus = node, bus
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
        node, wall = self.node, self.wall_us
        reaction = node.receive_batch(frames, time.perf_counter() if now_s is None else now_s, wall())
        if reaction.frames:
            self.io.send_all(reaction.frames)
        row = reaction.row
        if row is not None:
            node.answered(time.perf_counter(), wall())
            (self.recorder.append if self.recorder is not None else self.rows.append)(row)
            return True
        return False

    def run(self, max_idle_s: float | None = None) -> None:
        """Handle frames until STOP, a signal, or ``max_idle_s`` without any frame."""
        node, io, uds = self.node, self.io, self.node.uds
        uds_id = uds.rx_id
        timeout_s = node.timeout_s
        # One clock for the loop and the node (inside the TCG guest, HPET, a read costs 6 us).
        clock = time.perf_counter
        last_s = idle_since = answered_s = serviced_s = clock()  # last frame, answered WheelSpeed, UDS run
        while not node.stop_requested:
            busy = uds.busy
            t = clock()
            wait = last_s + timeout_s - t
            if busy:
                wait = min(wait, max(answered_s, serviced_s) + UDS_IDLE_S - t)
            f = io.recv(max(0.0, wait))
            now = clock()
            if f is not None:
                batch = [f]
                control = f.arbitration_id != uds_id
                while len(batch) < DRAIN_MAX and (g := io.recv(0.0)) is not None:
                    batch.append(g)
                    control = control or g.arbitration_id != uds_id
                if self.handle(batch, now):
                    answered_s = now
                if control:  # a tester's frames do not keep the ECU out of its timeout
                    last_s = idle_since = now
            elif now - last_s >= timeout_s:
                io.send_all(node.timeout(now))
                last_s = now
                if max_idle_s is not None and now - idle_since > max_idle_s:
                    break
            if (busy or uds.busy) and (answered_s == now or now - max(answered_s, serviced_s) >= UDS_IDLE_S):
                io.send_all(uds.service(now))
                serviced_s = now

    def record_to(self, path: Path) -> None:
        """Append the node's row of every period to ``path`` (``dbc.RowRecorder``)."""
        self.recorder = rec = dbc.RowRecorder(path, dbc.record.names(record.COLUMNS))
        # A new DTC is written at once, as an ECU writes its fault memory to non-volatile memory.
        self.node.memory.on_new = lambda mem: rec.update_meta(fault_memory=mem.as_dict())

    def close_record(self) -> None:
        if self.recorder is not None:
            self.recorder.close(**self.node.counters())
