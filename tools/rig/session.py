"""``abs-bench run``'s orchestration: hub, capture, the two node processes, the join.

Order: the hub (remote transport only), the capture on its own bus connection, the ECU,
the plant (waiting for the bench's START), then BenchControl START. The plant ends the
run at the scenario's stop or end time; then BenchControl STOP ends the ECU. Whatever
happens (a node failing, Ctrl-C, SIGTERM) every child is stopped, the capture is
flushed and closed, and the results are written from what the nodes recorded.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import dbc
from ecu.config import ecu_config
from plant_emulator.config import plant_config
from plant_emulator.record import COLUMNS as PLANT_RECORD_COLUMNS
from scenarios.common import read_run
from scenarios.faults import Fault, read_faults
from scenarios.reader import Document

from tools.rig.bench_control import BenchSender, run_key
from tools.rig.capture import Capture
from tools.errors import BenchError
from tools.rig.fault_memory import fault_summary, merge_fault_memory
from tools.analysis.join import join, load_record
from tools.analysis.results import write_results
from tools.rig.transport import Hub, Transport, terminate

READY_TIMEOUT_S = 300.0  # a node starts in about 1 s here, 20-30 s in the TCG guest, minutes there on a loaded host


@dataclass
class NodeProcess:
    """A node started as its own process, its output in ``DIR/<name>.txt``."""

    name: str
    argv: list[str]
    out: Path
    proc: subprocess.Popen[bytes] | None = None

    def start(self) -> "NodeProcess":
        self._fh = open(self.out, "wb")
        # A group of its own: a terminal's Ctrl-C reaches the bench, which stops the node in order.
        self.proc = subprocess.Popen(self.argv, stdout=self._fh, stderr=subprocess.STDOUT, process_group=0)
        return self

    def text(self) -> str:
        try:
            return self.out.read_text(errors="replace")
        except OSError:
            return ""

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if "ready on" in self.text():
                return
            if self.proc is not None and self.proc.poll() is not None:
                raise BenchError(f"{self.name} exited at start: {self.last_line()}")
            time.sleep(0.02)
        raise BenchError(f"{self.name} was not ready within {timeout_s:g} s")

    def last_line(self) -> str:
        lines = [ln for ln in self.text().splitlines() if ln.strip()]
        return lines[-1] if lines else "(no output)"

    def wait(self, timeout_s: float | None) -> int | None:
        assert self.proc is not None
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None

    killed_by_us: bool = False

    def kill(self) -> None:
        """SIGKILL, as a declared fault (the node gets no chance to write anything)."""
        if self.proc is not None and self.proc.poll() is None:
            self.killed_by_us = True
            self.proc.kill()
            self.proc.wait()

    def stop(self) -> int:
        """SIGTERM (the node writes its record and exits), then SIGKILL if it hangs."""
        if self.proc is None:
            return 0
        status = terminate(self.proc)
        self._fh.close()
        return status


@dataclass
class BenchResult:
    summary: dict[str, Any]
    statuses: dict[str, int]
    interrupted: bool
    notes: list[str] = field(default_factory=list)

    @property
    def failed(self) -> bool:
        return self.interrupted or any(s != 0 for s in self.statuses.values())


def _wait_period(plant_record: Path, period: int, mode: str, t_start: float, period_s: float, plant: NodeProcess) -> None:
    """Wait until the plant has reached ``period``: on the wall clock in real time, by its
    record's rows in lockstep (flushed every 50 periods)."""
    while plant.proc is not None and plant.proc.poll() is None:
        if mode == "realtime":
            if time.monotonic() - t_start >= period * period_s:
                return
        else:
            try:
                rows = plant_record.stat().st_size // (8 * len(PLANT_RECORD_COLUMNS))
            except OSError:
                rows = 0
            if rows >= period:
                return
        time.sleep(0.002)


def run_bench(doc: Document, transport: Transport, *, mode: str, out: Path, capture_format: str = ".log",
              seed: int = 0, cmd_timeout_s: float = 1.0, faults: tuple[Fault, ...] = (),
              sets: tuple[str, ...] = (), key_file: Path | None = None) -> BenchResult:  # fmt: skip
    """Run the scenario over the bus and write trace, params, summary, figure and capture.

    ``doc`` is the scenario with ``sets`` (``--set TABLE.KEY=VALUE``) applied; both node
    processes read the file and get the same ``--set`` arguments.

    Frame faults go to the plant (``--fault``); ``ecu_kill`` kills the ECU process at its
    start (SIGKILL) and starts a new one after its duration; ``plant_kill`` kills the plant.
    """
    pcfg, ecfg, run = plant_config(doc), ecu_config(doc), read_run(doc)  # refuse a bad scenario first
    faults = read_faults(doc, run.period_s) + tuple(faults)
    process_faults = sorted((f for f in faults if f.kind in ("ecu_kill", "plant_kill")), key=lambda f: f.start_s)
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob("ecu*.f64"):
        stale.unlink()
    for stale in ("plant.f64", "plant.json", *(p.name for p in out.glob("ecu*.json"))):
        (out / stale).unlink(missing_ok=True)
    key = run_key(out, key_file)
    interrupted = False
    notes: list[str] = []
    statuses: dict[str, int] = {}
    nodes: list[NodeProcess] = []
    hub = capture = None

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, on_term)
    old_int = signal.getsignal(signal.SIGINT)
    bench: BenchSender | None = None
    try:
        if transport.interface == "remote" and not transport.channel:
            hub = Hub(out / "hub.txt").start()
            transport = Transport("remote", hub.channel, transport.reason)
        bus_args = ["--interface", transport.interface, "--channel", transport.channel, "--key-file", str(key)]
        capture = Capture(out / f"capture{capture_format}", transport.bus_kwargs())
        # the bench sends on its capture connection: one hub client fewer
        bench = BenchSender(capture.bus, key)
        scenario = str(doc.path)
        set_args = [a for o in sets for a in ("--set", o)]

        def start_ecu(i: int) -> NodeProcess:
            name = "ecu" if i == 0 else f"ecu-{i}"
            node = NodeProcess("abs-ecu" if i == 0 else f"abs-ecu (restart {i})",
                               [sys.executable, "-m", "ecu.node", "--scenario", scenario, *set_args, *bus_args, "--mode", mode,
                                "--record", str(out / f"{name}.f64")], out / f"{name}.txt").start()  # fmt: skip
            nodes.append(node)
            node.wait_ready()
            return node

        ecu = start_ecu(0)
        frame_faults = [f"{f.kind}@{f.start_s}s" + ("" if math.isinf(f.duration_s) else f"+{f.duration_s}s") + f":{f.arg}"
                        for f in faults if f.kind not in ("ecu_kill", "plant_kill")]  # fmt: skip
        plant = NodeProcess("abs-plant", [sys.executable, "-m", "plant_emulator.node", "--scenario", scenario,
                                          *set_args, *bus_args, "--mode", mode, "--seed", str(seed), "--wait-start",
                                          "--cmd-timeout", str(cmd_timeout_s), "--record", str(out / "plant.f64"),
                                          *(a for f in frame_faults for a in ("--fault", f))],
                            out / "plant.txt").start()  # fmt: skip
        nodes.append(plant)
        plant.wait_ready()
        bmode = dbc.BenchMode.LOCKSTEP if mode == "lockstep" else dbc.BenchMode.REALTIME
        bench.send(dbc.BenchCommand.START, bmode)
        t_start = time.monotonic()
        for i, f in enumerate(process_faults, start=1):
            _wait_period(out / "plant.f64", int(f.start_s / run.period_s), mode, t_start, run.period_s, plant)
            if f.kind == "plant_kill":
                plant.kill()
                notes.append(f"fault {f.label()}: abs-plant killed")
                break
            ecu.kill()
            notes.append(f"fault {f.label()}: abs-ecu killed")
            if math.isinf(f.duration_s):
                continue
            _wait_period(out / "plant.f64", int(f.end_s / run.period_s), mode, t_start, run.period_s, plant)
            ecu = start_ecu(i)  # its --mode says whether time is the frames' sequence
        # Real time takes the scenario's duration; lockstep over a slow bus may take longer.
        budget = run.end_time_s * (3.0 if mode == "realtime" else 300.0) + 60.0  # TCG guests are 10-60x slower
        status = plant.wait(budget)
        if status is None:
            notes.append(f"abs-plant did not finish within {budget:.0f} s")
        bench.send(dbc.BenchCommand.STOP, bmode, dbc.BenchReason.RUN_COMPLETE)
        if ecu.proc is not None and ecu.proc.poll() is None and ecu.wait(5.0) is None:
            notes.append("abs-ecu did not stop on BenchControl STOP")
    except KeyboardInterrupt:
        interrupted = True
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the clean-up short
        notes.append("interrupted: every node stopped, the capture closed; results for the periods done")
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN if interrupted else old_term)
        for node in reversed(nodes):
            statuses[node.name] = node.stop()
        if capture is not None:
            capture.stop()
        if hub is not None:
            hub.stop()
    try:
        return _results(doc, out, transport, mode, capture_format, faults, run.period_s, pcfg, ecfg, nodes, statuses,
                        interrupted, notes, bench)  # fmt: skip
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)


def _results(doc: Document, out: Path, transport: Transport, mode: str, capture_format: str, faults: tuple[Fault, ...],
             period_s: float, pcfg: Any, ecfg: Any, nodes: list[NodeProcess], statuses: dict[str, int],
             interrupted: bool, notes: list[str], bench: BenchSender | None) -> BenchResult:  # fmt: skip
    """Join the nodes' records and write the results (also after an interruption)."""
    for node in nodes:
        if statuses.get(node.name, 0) not in (0, -signal.SIGTERM) and not node.killed_by_us:
            notes.append(f"{node.name} failed (status {statuses[node.name]}): {node.last_line()}")
    # A node stopped by our SIGTERM (an interruption) or killed as a declared fault is not a failure.
    statuses = {n.name: (0 if n.killed_by_us or (interrupted and statuses[n.name] == -signal.SIGTERM) else statuses[n.name])
                for n in nodes}  # fmt: skip
    plant_rec, plant_meta = load_record(out / "plant.f64", "plant")
    ecu_parts = [load_record(p, "ECU", required=False) for p in sorted(out.glob("ecu*.f64"))]
    ecu_rec = _concat([r for r, _ in ecu_parts])
    cols = join(plant_rec, ecu_rec)
    stopped = bool(plant_meta.get("stopped", False))
    memory: dict[str, dict] = {}
    for _, meta in ecu_parts:
        merge_fault_memory(memory, meta.get("fault_memory", {}))
    for who, meta in [("abs-plant", plant_meta)] + [("abs-ecu", m) for _, m in ecu_parts]:
        ended = meta.get("ended_by")
        if ended and bench is not None and not bench.sent_by_us(ended):
            notes.append(f"{who} ended by a BenchControl {ended.get('command')} the bench did not send "
                         f"(reason {ended.get('reason')}, seq {ended.get('seq')})")  # fmt: skip
            statuses[who] = statuses.get(who) or 4
    extra = {"transport": {"interface": transport.interface, "channel": transport.channel, "why": transport.reason},
             "mode": mode, "capture": str(out / f"capture{capture_format}"), "node_status": statuses, "notes": notes,
             "plant_counters": {k: v for k, v in plant_meta.items() if k != "columns"},
             "ecu_counters": [{k: v for k, v in meta.items() if k not in ("columns", "fault_memory")} for _, meta in ecu_parts],
             "intrusion": {"abs-plant": plant_meta.get("intrusion", {}),
                           "abs-ecu": _merged_intrusion([m for _, m in ecu_parts])},
             **fault_summary(faults, memory, cols, period_s)}  # fmt: skip
    if interrupted:
        extra["interrupted"] = f"interrupted after {len(cols.get('t_s', []))} periods; results for the periods done"
    extra.update(_capture_checks(out / f"capture{capture_format}"))
    summary = write_results(out, doc.name, cols, pcfg, ecfg, stopped, extra)
    return BenchResult(summary, statuses, interrupted, notes)


def _merged_intrusion(metas: list[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """The intrusion reports of the ECU and its restarts, counts added."""
    out: dict[str, dict[str, int]] = {}
    for meta in metas:
        for fid, kinds in meta.get("intrusion", {}).items():
            for kind, n in kinds.items():
                out.setdefault(fid, {})[kind] = out.get(fid, {}).get(kind, 0) + n
    return out


def _concat(records: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    records = [r for r in records if r]
    if not records:
        return {}
    return {k: np.concatenate([r[k] for r in records]) for k in records[0]}


def _capture_checks(path: Path) -> dict[str, Any]:
    """The capture's own checks: every WheelSpeed answered once, sequence contiguous, CRCs valid."""
    from tools.analysis.capture_log import check_capture, read_capture

    report = check_capture(read_capture(path))
    return {"capture_check": report.to_dict()}
