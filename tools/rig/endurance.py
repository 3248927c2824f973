"""The soak: ECU and plant as long-lived processes, real time at 1 ms, stop after stop.

Reports what a long run wears out: frames missing from the capture (sequence gaps the
sniffer saw), late and missing commands, the plant's own late periods, and each node's
resident memory at the start (after a warm-up) and at the end.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import dbc
from scenarios.reader import Document

from tools.rig.bench_control import BenchSender, run_key
from tools.rig.session import NodeProcess
from tools.rig.capture import Capture
from tools.analysis.capture_log import check_capture, read_capture
from tools.rig.transport import Hub, Transport

WARMUP_S = 10.0


def rss_kib(pid: int) -> int | None:
    """Resident set size of a process [KiB], from /proc (Linux)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def soak(doc: Document, transport: Transport, *, seconds: float, out: Path) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    hub = None
    nodes: list[NodeProcess] = []
    capture = None
    rss: dict[str, dict[str, int | None]] = {}
    try:
        if transport.interface == "remote" and not transport.channel:
            hub = Hub(out / "hub.txt").start()
            transport = Transport("remote", hub.channel, transport.reason)
        key = run_key(out, None)
        bus_args = ["--interface", transport.interface, "--channel", transport.channel, "--key-file", str(key)]
        capture = Capture(out / "capture.log", transport.bus_kwargs())
        bench = BenchSender(capture.bus, key)
        scenario = str(doc.path)
        ecu = NodeProcess("abs-ecu", [sys.executable, "-m", "ecu.node", "--scenario", scenario, *bus_args,
                                      "--record", str(out / "ecu.f64")], out / "ecu.txt").start()  # fmt: skip
        nodes.append(ecu)
        ecu.wait_ready()
        plant = NodeProcess("abs-plant", [sys.executable, "-m", "plant_emulator.node", "--scenario", scenario, *bus_args,
                                          "--mode", "realtime", "--wait-start", "--soak", str(seconds),
                                          "--record", str(out / "plant.f64")], out / "plant.txt").start()  # fmt: skip
        nodes.append(plant)
        plant.wait_ready()
        bench.send(dbc.BenchCommand.START, dbc.BenchMode.REALTIME)
        t0 = time.monotonic()
        time.sleep(min(WARMUP_S, seconds / 2))
        for n in nodes:
            rss[n.name] = {"start_kib": rss_kib(n.proc.pid) if n.proc else None}
        while plant.proc is not None and plant.proc.poll() is None and time.monotonic() - t0 < seconds - 1.0:
            time.sleep(0.5)
        for n in nodes:
            rss[n.name]["end_kib"] = rss_kib(n.proc.pid) if n.proc else None
        plant.wait(seconds + 60)
        bench.send(dbc.BenchCommand.STOP, dbc.BenchMode.REALTIME, dbc.BenchReason.RUN_COMPLETE)
        ecu.wait(5.0)
    finally:
        for n in reversed(nodes):
            n.stop()
        if capture is not None:
            capture.stop()
        if hub is not None:
            hub.stop()
    report = check_capture(read_capture(out / "capture.log")).to_dict()
    plant_meta = json.loads((out / "plant.json").read_text())
    ecu_json = out / "ecu.json"
    ecu_meta = json.loads(ecu_json.read_text()) if ecu_json.exists() else {}
    for big in ("plant.f64", "ecu.f64"):  # ten minutes of rows: the counters in the .json are what matters
        (out / big).unlink(missing_ok=True)
    growth = {k: ((v["end_kib"] - v["start_kib"]) / v["start_kib"] if v.get("start_kib") and v.get("end_kib") else None)
              for k, v in rss.items()}  # fmt: skip
    result = {
        "seconds": seconds,
        "transport": transport.reason,
        "periods": plant_meta.get("periods"),
        "capture_frames": report.get("frames"),
        "frames_missing_from_capture": report["seq"]["missing"],
        "seq_gaps": report["seq"]["gaps"],
        "unanswered": report["pairing"]["unanswered"],
        "commands_late": plant_meta.get("late"),
        "commands_missing": plant_meta.get("lost"),
        "plant_late_periods": plant_meta.get("late_periods"),
        "ecu_late_periods": ecu_meta.get("late_periods"),
        "rss": rss,
        "rss_growth": growth,
    }
    (out / "soak.json").write_text(json.dumps(result, indent=2) + "\n")
    return result
