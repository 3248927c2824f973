"""Lockstep in one process and one thread: the two sans-I/O nodes handing frames to each other.

The plant gives period k's frames, the ECU takes each and answers, the plant takes the
answers and integrates; no bus, no threads, so no scheduler between the two. The same
node objects (``ecu.bus_node``, ``plant_emulator.bus_node``) as the separate processes
drive, for tests and for the benchmark's speed figure. Authenticated as on the bus: with
the ``secoc`` given, or a fresh random key for the run (``unauthenticated=True``: the
benchmark's baseline). ``attacker``: a third node on the same "bus" (tests): it sees
every frame and may add frames of its own for either node.
"""

from __future__ import annotations

import gc
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

import dbc
from dbc import CanFrame, SecOC
from dbc.record import names
from ecu import record as ecu_record
from ecu.bus_node import EcuNode
from ecu.config import ecu_config
from plant_emulator import record as plant_record
from plant_emulator.bus_node import PlantNode
from plant_emulator.config import plant_config
from scenarios.common import read_run
from scenarios.faults import Fault, read_faults
from scenarios.reader import Document
from tools.analysis.join import join, rows_as_columns
from tools.rig.fault_memory import merge_fault_memory


@dataclass
class InProcessRun:
    plant: PlantNode
    ecu: EcuNode | None  # None: killed at the end of the run
    periods: int
    wall_s: float
    ecu_restarts: int = 0
    fault_memory: dict | None = None  # merged over ECU restarts
    plant_rows: list = field(default_factory=list)
    ecu_rows: list = field(default_factory=list)  # every ECU's rows, restarts included

    def trace(self) -> dict[str, np.ndarray]:
        """The joined trace (the columns of ``abs-bench sim``), from the nodes' rows."""
        return join(rows_as_columns(self.plant_rows, names(plant_record.COLUMNS)),
                    rows_as_columns(self.ecu_rows, names(ecu_record.COLUMNS)))  # fmt: skip

    @property
    def realtime_factor(self) -> float:
        """Simulated time over wall time."""
        return self.periods * self.plant.cfg.period_s / self.wall_s if self.wall_s > 0 else float("inf")


# attacker(k, frames seen) -> (frames for the ECU, frames for the plant), added after the genuine ones
Attacker = Callable[[int, list[CanFrame]], tuple[list[CanFrame], list[CanFrame]]]


def _to_ecu(ecu: EcuNode | None, frames: list[CanFrame], plant: PlantNode, rows: list, wall_us: int,
            seen: list[CanFrame] | None = None) -> None:  # fmt: skip
    """Hand the plant's frames to the ECU (if it runs) and its answers back to the plant;
    ``wall_us``: the period's time on the SecOC freshness clock, the same for both nodes."""
    if seen is not None:
        seen.extend(frames)
    if ecu is None:
        return
    clock = time.perf_counter
    for f in frames:
        reaction = ecu.receive(f, clock(), wall_us)
        for g in reaction.frames:
            plant.receive(g, wall_us)
        if seen is not None:
            seen.extend(reaction.frames)
        if reaction.row is not None:
            ecu.answered(clock(), wall_us)
            rows.append(reaction.row)


def run_lockstep(doc: Document, *, seed: int = 0, max_periods: int | None = None, faults: tuple[Fault, ...] = (),
                 secoc: SecOC | None = None, unauthenticated: bool = False,
                 attacker: Attacker | None = None) -> InProcessRun:  # fmt: skip
    """Run the scenario in lockstep through both nodes in this thread.

    Frame faults go to the plant's injector; ``ecu_kill`` is played by not handing frames
    to the ECU for its duration and then starting a fresh ECU (a restart: no state kept);
    ``plant_kill`` ends the run at its start.
    """
    run = read_run(doc)
    faults = read_faults(doc, run.period_s) + tuple(faults)
    if secoc is None and not unauthenticated:
        secoc = SecOC(os.urandom(16))  # a key for this run only
    plant = PlantNode(plant_config(doc), end_time_s=run.end_time_s, stop_speed_mps=run.stop_speed_mps,
                      lockstep=True, seed=seed, faults=faults, secoc=secoc)  # fmt: skip
    ecfg = ecu_config(doc)

    def fresh_ecu() -> EcuNode:
        node = EcuNode(ecfg, secoc=secoc)
        node.lockstep = True  # as the bench's START (mode LOCKSTEP) would say
        return node

    ecu: EcuNode | None = fresh_ecu()
    plant_rows: list = []
    ecu_rows: list = []
    memory: dict[str, dict] = {}
    restarts = 0
    kills = [f for f in faults if f.kind == "ecu_kill"]
    plant_kill = min((f.start_s for f in faults if f.kind == "plant_kill"), default=None)
    n = plant.n_max if max_periods is None else min(plant.n_max, max_periods)
    # A period makes no reference cycles, only short-lived records and the growing row
    # lists, which the cyclic collector would walk again and again (about a tenth of the
    # loop's time here); reference counting frees everything else as it goes.
    collecting = gc.isenabled()
    gc.disable()
    # The SecOC freshness clock of the run: the period's time from the wall clock at the
    # start, one value per period for both nodes (the nodes read no clock).
    w0_us, t_us = dbc.wall_clock_us(), round(run.period_s * 1e6)
    try:
        t0 = time.perf_counter()
        for k in range(n):
            t = k * run.period_s
            if plant_kill is not None and t >= plant_kill:
                break
            dead = any(f.active(t) for f in kills)
            if dead and ecu is not None:
                merge_fault_memory(memory, ecu.memory.as_dict())
                ecu = None  # killed: its frames still arrive at the bus, nobody reads them
            elif not dead and ecu is None:
                ecu = fresh_ecu()  # restarted: a fresh process knows nothing
                restarts += 1
            seen: list[CanFrame] | None = None if attacker is None else []
            wall_us = w0_us + k * t_us
            seq, frames = plant.period(k, send_us=wall_us)
            _to_ecu(ecu, frames, plant, ecu_rows, wall_us, seen)
            if attacker is not None and seen is not None:
                to_ecu, to_plant = attacker(k, seen)
                for f in to_plant:
                    plant.receive(f, wall_us)
                _to_ecu(ecu, to_ecu, plant, ecu_rows, wall_us)
            cmd, late = plant.command(seq)
            end = plant.end_period(k, seq, cmd, late)
            plant_rows.append(end.row)
            _to_ecu(ecu, end.frames, plant, ecu_rows, wall_us)
            if not end.running:
                break
        wall = time.perf_counter() - t0
    finally:
        if collecting:
            gc.enable()
    if ecu is not None:
        merge_fault_memory(memory, ecu.memory.as_dict())
    return InProcessRun(plant, ecu, plant.counters.periods, wall, restarts, memory, plant_rows, ecu_rows)
