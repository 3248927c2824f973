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
    bus_args = ["--interface", transport.interface, "--channel", transport.channel]
    ecu = NodeProcess("abs-ecu", ecu_reaction.argv(python, transport.interface, transport.channel, scenario),
                      out / f"{name}-ecu.txt")  # fmt: skip
    plant = NodeProcess("abs-plant", [python, "-m", "plant_emulator.node", "--scenario", scenario, *bus_args,
                                      "--mode", mode, "--wait-start", "--start-timeout", str(ready_timeout_s)],
                        out / f"{name}-plant.txt")  # fmt: skip
    path = out / f"{name}.log"
    sniffer = None
    bench_mode = dbc.BenchMode.LOCKSTEP if mode == "lockstep" else dbc.BenchMode.REALTIME
    codec = dbc.get_codec()
    try:
        ecu.start()
        plant.start()
        ecu.wait_ready(ready_timeout_s)
        plant.wait_ready(ready_timeout_s)
        sniffer = open_sniffer(path, transport)
        with can.Bus(**transport.bus_kwargs()) as bench:
            bench.send(dbc.to_message(*codec.encode(dbc.BenchControl(dbc.BenchCommand.START, bench_mode, 1, 0))))
            status = plant.wait(run_timeout_s)
            if status is None:
                raise TimeoutError(f"abs-plant did not finish within {run_timeout_s:g} s")
            bench.send(dbc.to_message(*codec.encode(dbc.BenchControl(dbc.BenchCommand.STOP, bench_mode, 2, 0))))
        time.sleep(0.1)
    finally:
        if sniffer is not None:
            sniffer.stop()
        plant.stop()
        ecu.stop()
    return PairRun(path, plant.last_line(), status)
