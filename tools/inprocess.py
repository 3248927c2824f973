"""Lockstep in one process and one thread: both nodes' shells over python-can's virtual bus.

The plant sends period k's frames, the ECU handles what it received and answers, the
plant takes the answer and integrates; no threads, so no scheduler between the two. The
same node code as the separate processes, for tests and for the benchmark's speed figure.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import can

import dbc
from ecu.config import ecu_config
from ecu.node import EcuNode
from plant_emulator.config import plant_config
from plant_emulator.node import PlantNode
from scenarios.common import read_run
from scenarios.reader import Document

_channels = itertools.count()


@dataclass
class InProcessRun:
    plant: PlantNode
    ecu: EcuNode
    periods: int
    wall_s: float

    @property
    def realtime_factor(self) -> float:
        """Simulated time over wall time."""
        return self.periods * self.plant.cfg.period_s / self.wall_s if self.wall_s > 0 else float("inf")


def run_lockstep(doc: Document, *, seed: int = 0, max_periods: int | None = None) -> InProcessRun:
    """Run the scenario in lockstep through both node shells on a virtual bus."""
    run = read_run(doc)
    channel = f"abs-bench-inprocess-{next(_channels)}"
    plant_bus = can.Bus(interface="virtual", channel=channel)
    ecu_bus = can.Bus(interface="virtual", channel=channel)
    try:
        plant = PlantNode(plant_config(doc), plant_bus, end_time_s=run.end_time_s, stop_speed_mps=run.stop_speed_mps,
                          mode="lockstep", seed=seed)  # fmt: skip
        ecu = EcuNode(ecu_config(doc), ecu_bus)
        ecu.lockstep = True
        n = plant.n_max if max_periods is None else min(plant.n_max, max_periods)
        t0 = time.perf_counter()
        plant.begin()
        k = 0
        for k in range(n):
            seq = plant.send_period(k)
            while (m := ecu_bus.recv(0)) is not None:
                ecu.handle(m)
            while (m := plant_bus.recv(0)) is not None:
                plant._handle(m)
            cmd = plant._pending if plant._pending is not None and plant._pending.seq == seq else None
            plant.counters.lost += cmd is None
            if not plant.end_period(k, seq, cmd, False):
                break
        wall = time.perf_counter() - t0
        return InProcessRun(plant, ecu, plant.counters.periods, wall)
    finally:
        plant_bus.shutdown()
        ecu_bus.shutdown()


__all__ = ["InProcessRun", "run_lockstep", "dbc"]
