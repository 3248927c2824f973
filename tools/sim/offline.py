"""The offline loop: plant and ECU cores stepped in one process, no bus.

The ECU sees exactly what the bus would give it: measured values and the torque
request pass through the DBC signals' scaling (``dbc.quantise``), so that a lockstep run
over CAN reproduces this trace. Each period gives one row of each node's record (the
same ``record.row`` the nodes write), joined like a bus run's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from dbc.record import names
from ecu import record as ecu_record
from ecu.config import EcuConfig, ecu_config
from ecu.core import EcuInput, EcuState
from plant_emulator import record as plant_record
from plant_emulator.config import plant_config
from plant_emulator.plant import Plant, PlantConfig, noise_samples
from plant_emulator.sensor import SensorStatus
from scenarios.common import read_run
from scenarios.reader import Document
from tools.analysis.join import join, rows_as_columns

Quantiser = Callable[[str, float], float]


def _identity(_: str, value: float) -> float:
    return value


def bus_quantiser() -> Quantiser:
    """Round values as the DBC's signals carry them (the bus's resolution and range)."""
    from dbc import quantise

    table = {
        "wheel_speed": ("WheelSpeed", "WheelSpeedMeas"),
        "brake_demand": ("WheelSpeed", "BrakeDemand"),
        "v_ref": ("VehicleSpeedRef", "VehicleSpeedRefMeas"),
        "torque_request": ("BrakeCmd", "BrakeTorqueReq"),
    }
    return lambda what, value: quantise(*table[what], value)


@dataclass
class OfflineRun:
    plant_cfg: PlantConfig
    ecu_cfg: EcuConfig
    columns: dict[str, np.ndarray]
    stopped: bool  # ended below the stop speed (not at the end time)


def simulate(doc: Document, *, quantiser: Quantiser | None = None, seed: int = 0,
             observe: Callable[[EcuState], None] | None = None) -> OfflineRun:  # fmt: skip
    """Run a scenario to its stop or end time; one trace row per ECU period. ``observe``,
    if given, sees the ECU's state after each period (what the trace does not carry: the
    observers' and the controller's internals)."""
    run = read_run(doc)
    pcfg = plant_config(doc)
    ecfg = ecu_config(doc)
    q = quantiser or _identity
    plant = Plant(pcfg)
    core = ecfg.core
    n_max = int(round(run.end_time_s / run.period_s))
    noise = noise_samples(seed, n_max)
    r_w = core.p.r_w

    plant_rows: list[list[float]] = []
    ecu_rows: list[list[float]] = []
    pst = plant.initial()
    pst, meas = plant.measure(pst, *noise[0])
    est = ecfg.initial_state(q("wheel_speed", meas.omega_w_radps))
    stopped = False
    for k in range(n_max):
        inp = EcuInput(
            omega_w_radps=q("wheel_speed", meas.omega_w_radps),
            sensor_ok=meas.status == SensorStatus.OK,
            brake_demand_nm=q("brake_demand", meas.brake_demand_nm),
            v_ref_mps=q("v_ref", meas.v_ref_mps),
        )
        est, out = core.step(est, inp)
        if observe is not None:
            observe(est)
        cmd = q("torque_request", out.brake_torque_nm)
        new, res = plant.advance(pst, cmd)
        ecu_rows.append(ecu_record.row(k, plant.t(pst), inp, out, est, r_w, 0.0))
        plant_rows.append(plant_record.row(plant, k, pst, meas, cmd, res, True, False, 0.0))
        pst = new
        if plant.speed_mps(pst) < run.stop_speed_mps:
            stopped = True
            break
        pst, meas = plant.measure(pst, *noise[k + 1])
    columns = join(rows_as_columns(plant_rows, names(plant_record.COLUMNS)),
                   rows_as_columns(ecu_rows, names(ecu_record.COLUMNS)))  # fmt: skip
    return OfflineRun(pcfg, ecfg, columns, stopped)
