"""(e) Lockstep speed: periods per second and the real-time factor, per transport.

* ``cores``: the plant and ECU cores alone, no bus (``tools.sim.offline.simulate`` with the
  bus quantiser);
* ``inprocess``: both node shells in one thread over the in-process link
  (``tools.sim.lockstep.run_lockstep``): the target's "one process";
* ``inprocess_pure``: the same in a fresh process with ``ABS_BENCH_PURE=1``, the plain
  Python sources without the mypyc build (``tools/native.py``), beside it in the same run;
* ``remote`` / ``socketcan``: ``abs-bench run --mode lockstep`` with the two nodes as
  processes (``tools.rig.session.run_bench``). Its speed is taken from its capture, first
  WheelSpeed to last BrakeCmd, so the processes' start and the result files are not in it;
  the whole run's wall time is reported beside it. Where a node takes longer to start than
  ``run_bench`` waits (inside the TCG guest), the same two node commands run under
  ``nodes.run_pair`` instead, and the row says so.

The real-time factor is simulated time over wall time (periods x 1 ms / wall). The
in-process rows run ``repeats`` times and report the fastest (``wall_s``, as ``timeit``
does: the runs differ only by what else the machine did meanwhile) with the median
beside it (``median_wall_s``).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import dbc
from scenarios.common import read_run
from scenarios.reader import Document
from tools import native
from tools.analysis.capture_log import read_capture
from tools.rig.session import run_bench
from tools.rig.transport import Transport
from tools.sim.lockstep import run_lockstep
from tools.sim.offline import bus_quantiser, simulate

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
    median_wall_s: float | None = None  # in process: the median of the repeats
    native: str = ""  # the mypyc build's status in the process that ran it

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def of(cls, transport: str, what: str, periods: int, wall_s: float, period_s: float, **kw: Any) -> Lockstep:
        rate = periods / wall_s if wall_s > 0 else float("inf")
        return cls(transport, what, periods, wall_s, rate, rate * period_s, **kw)


def cores(doc: Document, repeats: int = 5) -> Lockstep:
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run = simulate(doc, quantiser=bus_quantiser())
        walls.append(time.perf_counter() - t0)
    return Lockstep.of("cores", "plant + ECU cores, no bus (tools.sim.offline.simulate)", len(run.columns["t_s"]),
                       min(walls), run.plant_cfg.period_s, median_wall_s=statistics.median(walls),
                       native=native.status()[1])  # fmt: skip


def inprocess(doc: Document, repeats: int = 5, transport: str = "inprocess", authenticated: bool = False) -> Lockstep:
    """Both nodes in one thread (``run_lockstep``), best of ``repeats``; without SecOC (the
    speed target's row, as it was measured before authentication) or with a run's key."""
    walls = []
    for _ in range(repeats):
        r = run_lockstep(doc, unauthenticated=not authenticated)
        walls.append(r.wall_s)
    note = "" if r.plant.counters.lost == 0 else f"{r.plant.counters.lost} commands lost"
    how = "mypyc build" if native.compiled() else "plain Python"
    how += ", SecOC on" if authenticated else ", no SecOC"
    return Lockstep.of(transport, f"both nodes, one thread (tools.sim.lockstep), {how}",
                       r.periods, min(walls), r.plant.cfg.period_s, note=note, median_wall_s=statistics.median(walls),
                       native=native.status()[1])  # fmt: skip


def inprocess_pure(doc: Document, repeats: int = 5) -> Lockstep:
    """``inprocess`` in a fresh interpreter with the mypyc build off (``ABS_BENCH_PURE=1``)."""
    code = ("import json, sys; from scenarios.reader import load; from tools.benchmark.lockstep_speed import inprocess; "
            f"print(json.dumps(inprocess(load(sys.argv[1]), {repeats}, 'inprocess_pure').to_dict()))")  # fmt: skip
    env = native.plain_env()
    done = subprocess.run([sys.executable, "-c", code, str(doc.path)], capture_output=True, text=True, env=env,
                          timeout=600, check=False)  # fmt: skip
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"the plain-Python lockstep run failed: {last}")
    return Lockstep(**json.loads(done.stdout.strip().splitlines()[-1]))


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
    ws = cap.t_s[cap.arbitration_id == dbc.frame_id(dbc.WheelSpeed)]
    bc = cap.t_s[cap.arbitration_id == dbc.frame_id(dbc.BrakeCmd)]
    wall = float(bc[-1] - ws[0]) if len(ws) and len(bc) else float("nan")
    return Lockstep.of(transport.interface, what, len(ws), wall, read_run(doc).period_s, total_wall_s=total_s, note=note)
