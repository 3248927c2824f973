"""(e) Lockstep speed: periods per second and the real-time factor, per transport.

* ``cores``: the plant and ECU cores alone, no bus (``tools.offline.simulate`` with the
  bus quantiser);
* ``inprocess``: both node shells in one thread over python-can's virtual bus
  (``tools.inprocess.run_lockstep``): the target's "one process";
* ``remote`` / ``socketcan``: ``abs-bench run --mode lockstep`` with the two nodes as
  processes (``tools.bench_run.run_bench``). Its speed is taken from its capture, first
  WheelSpeed to last BrakeCmd, so the processes' start and the result files are not in it;
  the whole run's wall time is reported beside it. Where a node takes longer to start than
  ``run_bench`` waits (inside the TCG guest), the same two node commands run under
  ``nodes.run_pair`` instead, and the row says so.

The real-time factor is simulated time over wall time (periods x 1 ms / wall).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from scenarios.common import read_run
from scenarios.reader import Document
from tools.bench_run import run_bench
from tools.capture_analysis import read_capture
from tools.inprocess import run_lockstep
from tools.offline import bus_quantiser, simulate
from tools.transport import Transport

from .nodes import run_pair


@dataclass(frozen=True)
class Lockstep:
    """One transport's lockstep speed."""

    transport: str
    what: str
    periods: int
    wall_s: float  # the loop alone
    steps_per_s: float
    realtime_factor: float
    total_wall_s: float | None = None  # processes: the whole run, start and results included
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def of(cls, transport: str, what: str, periods: int, wall_s: float, period_s: float, **kw: Any) -> Lockstep:
        rate = periods / wall_s if wall_s > 0 else float("inf")
        return cls(transport, what, periods, wall_s, rate, rate * period_s, **kw)


def cores(doc: Document) -> Lockstep:
    t0 = time.perf_counter()
    run = simulate(doc, quantiser=bus_quantiser())
    wall = time.perf_counter() - t0
    return Lockstep.of("cores", "plant + ECU cores, no bus (tools.offline.simulate)", len(run.columns["t_s"]), wall,
                       run.plant_cfg.period_s)  # fmt: skip


def inprocess(doc: Document) -> Lockstep:
    r = run_lockstep(doc)
    note = "" if r.plant.counters.lost == 0 else f"{r.plant.counters.lost} commands lost"
    return Lockstep.of("inprocess", "both node shells, one thread, python-can virtual bus (tools.inprocess)",
                       r.periods, r.wall_s, r.plant.cfg.period_s, note=note)  # fmt: skip


def processes(doc: Document, transport: Transport, out: Path) -> Lockstep:
    """``abs-bench run --mode lockstep`` on ``transport``; speed from its capture."""
    t0 = time.perf_counter()
    result = run_bench(doc, transport, mode="lockstep", out=out)
    total = time.perf_counter() - t0
    note = "; ".join(result.notes) if result.failed or result.notes else ""
    return _from_capture(doc, out / "capture.log", f"abs-plant + abs-ecu processes, {transport.reason}", transport,
                         total, note)  # fmt: skip


def own_processes(doc: Document, transport: Transport, out: Path, why: str) -> Lockstep:
    """The same two node commands in lockstep under ``nodes.run_pair`` (see the module doc)."""
    t0 = time.perf_counter()
    run = run_pair(transport, str(doc.path), "lockstep", out, "lockstep")
    total = time.perf_counter() - t0
    what = f"abs-plant + abs-ecu processes, {transport.reason} (tools.benchmark.nodes, not run_bench: {why})"
    return _from_capture(doc, run.capture, what, transport, total, run.plant_line)


def _from_capture(doc: Document, path: Path, what: str, transport: Transport, total_s: float, note: str) -> Lockstep:
    cap = read_capture(path)
    ws = cap.t_s[cap.arbitration_id == 0x0B0]
    bc = cap.t_s[cap.arbitration_id == 0x0A0]
    wall = float(bc[-1] - ws[0]) if len(ws) and len(bc) else float("nan")
    return Lockstep.of(transport.interface, what, len(ws), wall, read_run(doc).period_s, total_wall_s=total_s, note=note)
