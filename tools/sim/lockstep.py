"""Lockstep in one process and one thread: both nodes' shells over an in-process link.

The plant sends period k's frames, the ECU handles what it received and answers, the
plant takes the answer and integrates; no threads, so no scheduler between the two. The
same node code as the separate processes, for tests and for the benchmark's speed figure.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field

from ecu.config import ecu_config
from ecu.shell import RECORD_COLUMNS as ECU_RECORD_COLUMNS
from ecu.shell import EcuNode
from plant_emulator.config import plant_config
from plant_emulator.shell import PlantNode
from scenarios.common import read_run
from scenarios.faults import Fault, read_faults

from scenarios.reader import Document

from tools.rig.fault_memory import merge_fault_memory
from tools.sim.loopback import link


@dataclass
class InProcessRun:
    plant: PlantNode
    ecu: EcuNode | None  # None: killed at the end of the run
    periods: int
    wall_s: float
    ecu_restarts: int = 0
    fault_memory: dict | None = None  # merged over ECU restarts
    ecu_rows: list = field(default_factory=list)  # every ECU's rows, restarts included

    def trace(self) -> dict:
        """The joined trace (the columns of ``abs-bench sim``), from the nodes' in-memory rows."""
        import numpy as np

        from plant_emulator.shell import RECORD_COLUMNS as PLANT_COLUMNS

        from tools.analysis.join import join

        p = np.array(self.plant.rows, dtype=float).reshape(len(self.plant.rows), len(PLANT_COLUMNS))
        rows = self.ecu_rows
        e = np.array(rows, dtype=float).reshape(len(rows), len(ECU_RECORD_COLUMNS))
        return join({c: p[:, i] for i, c in enumerate(PLANT_COLUMNS)}, {c: e[:, i] for i, c in enumerate(ECU_RECORD_COLUMNS)})

    @property
    def realtime_factor(self) -> float:
        """Simulated time over wall time."""
        return self.periods * self.plant.cfg.period_s / self.wall_s if self.wall_s > 0 else float("inf")


def run_lockstep(doc: Document, *, seed: int = 0, max_periods: int | None = None,
                 faults: tuple[Fault, ...] = ()) -> InProcessRun:  # fmt: skip
    """Run the scenario in lockstep through both node shells over an in-process link (``tools.sim.loopback``).

    Frame faults go to the plant's injector; ``ecu_kill`` is played by not handing frames
    to the ECU for its duration and then starting a fresh ECU (a restart: no state kept);
    ``plant_kill`` ends the run at its start.
    """
    run = read_run(doc)
    faults = read_faults(doc, run.period_s) + tuple(faults)
    plant_bus, ecu_bus = link(2, "inprocess")
    collecting = gc.isenabled()
    try:
        plant = PlantNode(plant_config(doc), plant_bus, end_time_s=run.end_time_s, stop_speed_mps=run.stop_speed_mps,
                          mode="lockstep", seed=seed, faults=faults)  # fmt: skip
        ecfg = ecu_config(doc)
        first = EcuNode(ecfg, ecu_bus)
        first.lockstep = True
        ecu_rows: list = first.rows
        ecu: EcuNode | None = first
        memory: dict[str, dict] = {}
        restarts = 0
        kills = [f for f in faults if f.kind == "ecu_kill"]
        plant_kill = min((f.start_s for f in faults if f.kind == "plant_kill"), default=None)
        n = plant.n_max if max_periods is None else min(plant.n_max, max_periods)
        # A period makes no reference cycles, only short-lived records and the growing row
        # lists, which the cyclic collector would walk again and again (about a tenth of the
        # loop's time here); reference counting frees everything else as it goes.
        gc.disable()
        t0 = time.perf_counter()
        plant.begin()
        k = 0
        for k in range(n):
            t = k * run.period_s
            if plant_kill is not None and t >= plant_kill:
                break
            seq = plant.send_period(k)
            dead = any(f.active(t) for f in kills)
            if dead and ecu is not None:
                merge_fault_memory(memory, ecu.memory.as_dict())
                ecu = None  # killed: its frames still arrive at the bus, nobody reads them
            elif not dead and ecu is None:
                ecu = EcuNode(ecfg, ecu_bus)  # restarted: a fresh process knows nothing
                ecu.lockstep = True
                ecu.rows = ecu_rows
                restarts += 1
            while (m := ecu_bus.recv(0)) is not None:
                if ecu is not None:
                    ecu.handle(m)
            while (m := plant_bus.recv(0)) is not None:
                plant._handle(m)
            cmd = plant._pending if plant._pending is not None and plant._pending.seq == seq else None
            plant.counters.lost += cmd is None
            if not plant.end_period(k, seq, cmd, False):
                break
        wall = time.perf_counter() - t0
        if ecu is not None:
            merge_fault_memory(memory, ecu.memory.as_dict())
        return InProcessRun(plant, ecu, plant.counters.periods, wall, restarts, memory, ecu_rows)
    finally:
        if collecting:
            gc.enable()
        plant_bus.shutdown()
        ecu_bus.shutdown()
