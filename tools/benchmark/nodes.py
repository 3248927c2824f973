"""The two nodes as processes, started at once, sniffed, and released by BenchControl START.

``abs-bench run`` (``tools.rig.session.run_bench``) starts the ECU, waits up to 20 s for it,
then the plant, and writes every result file. The bench needs less: the nodes and a capture.
Here both start together (the plant with ``--wait-start``), each may take ``ready_timeout_s``
(a Python process takes 20-30 s to start inside the TCG guest), and START goes out once both
are ready and the sniffer listens. The plant ends the run at the scenario's stop or end time;
then the ECU is stopped.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import can

import dbc
from tools.rig.bench_control import BenchSender, run_key
from tools.rig.session import NodeProcess
from tools.rig.transport import Transport

from . import ecu_reaction
from .sniffer import open_sniffer


@dataclass(frozen=True)
class PairRun:
    capture: Path
    plant_line: str  # the plant's last line: its counters
    status: int


def run_pair(transport: Transport, scenario: str, mode: str, out: Path, name: str, *,
             python: str = sys.executable, ready_timeout_s: float = 120.0, run_timeout_s: float = 600.0) -> PairRun:  # fmt: skip
    """abs-ecu and abs-plant ``--mode MODE`` on ``transport``; the capture is ``out/NAME.log``."""
    out.mkdir(parents=True, exist_ok=True)
    key = run_key(out, None)
    bus_args = ["--interface", transport.interface, "--channel", transport.channel, "--key-file", str(key)]
    ecu_argv = [a for a in ecu_reaction.argv(python, transport.interface, transport.channel, scenario) if a != "--no-auth"]
    ecu = NodeProcess("abs-ecu", [*ecu_argv, "--key-file", str(key)], out / f"{name}-ecu.txt")
    plant = NodeProcess("abs-plant", [python, "-m", "plant_emulator.node", "--scenario", scenario, *bus_args,
                                      "--mode", mode, "--wait-start", "--start-timeout", str(ready_timeout_s)],
                        out / f"{name}-plant.txt")  # fmt: skip
    path = out / f"{name}.log"
    sniffer = None
    bench_mode = dbc.BenchMode.LOCKSTEP if mode == "lockstep" else dbc.BenchMode.REALTIME
    try:
        ecu.start()
        plant.start()
        ecu.wait_ready(ready_timeout_s)
        plant.wait_ready(ready_timeout_s)
        sniffer = open_sniffer(path, transport)
        with can.Bus(**transport.bus_kwargs()) as bus:
            bench = BenchSender(bus, key)
            bench.send(dbc.BenchCommand.START, bench_mode)
            status = plant.wait(run_timeout_s)
            if status is None:
                raise TimeoutError(f"abs-plant did not finish within {run_timeout_s:g} s")
            bench.send(dbc.BenchCommand.STOP, bench_mode, dbc.BenchReason.RUN_COMPLETE)
        time.sleep(0.1)
    finally:
        if sniffer is not None:
            sniffer.stop()
        plant.stop()
        ecu.stop()
    return PairRun(path, plant.last_line(), status)
