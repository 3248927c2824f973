"""The offline loop: plant and ECU cores stepped in one process, no bus.

The ECU sees exactly what the bus would give it: measured values and the torque
request pass through the DBC signals' scaling (``dbc.quantise``), so that a lockstep run
over CAN reproduces this trace.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ecu.config import EcuConfig, ecu_config
from ecu.core import EcuInput
from ecu.observer import internals
from plant_emulator.config import plant_config
from plant_emulator.plant import Plant, PlantConfig, noise_samples
from plant_emulator.sensor import SensorStatus
from scenarios.reader import Document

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


def simulate(doc: Document, *, quantiser: Quantiser | None = None, seed: int = 0) -> OfflineRun:
    """Run a scenario to its stop or end time; one trace row per ECU period."""
    from scenarios.common import read_run

    run = read_run(doc)
    pcfg = plant_config(doc)
    ecfg = ecu_config(doc)
    q = quantiser or _identity
    plant = Plant(pcfg)
    core = ecfg.core
    n_max = int(round(run.end_time_s / run.period_s))
    noise = noise_samples(seed, n_max)

    rows: dict[str, list[float]] = {name: [] for name in _ROW}
    pst = plant.initial()
    pst, meas = plant.measure(pst, *noise[0])
    y0 = q("wheel_speed", meas.omega_w_radps)
    est = ecfg.initial_state(y0)
    stopped = False
    for k in range(n_max):
        y = q("wheel_speed", meas.omega_w_radps)
        inp = EcuInput(
            omega_w_radps=y,
            sensor_ok=meas.status == SensorStatus.OK,
            brake_demand_nm=q("brake_demand", meas.brake_demand_nm),
            v_ref_mps=q("v_ref", meas.v_ref_mps),
        )
        est, out = core.step(est, inp)
        cmd = q("torque_request", out.brake_torque_nm)
        new, res = plant.advance(pst, cmd)
        _append(rows, plant, pst, y, out, cmd, res, internals(est.observer))
        pst = new
        if plant.speed_mps(pst) < run.stop_speed_mps:
            stopped = True
            break
        pst, meas = plant.measure(pst, *noise[k + 1])
    columns = {name: np.asarray(vals, dtype=float) for name, vals in rows.items()}
    return OfflineRun(pcfg, ecfg, columns, stopped)


_ROW = (
    "t_s", "v_mps", "omega_v_radps", "omega_w_radps", "slip", "slip_target", "brake_torque_cmd_nm",
    "brake_torque_nm", "s", "mu", "mu_peak_road", "distance_m", "omega_w_meas_radps", "v_est_mps",
    "omega_v_est_radps", "slip_est", "k_gain", "saturated", "mode", "substeps", "omega_w_est_radps", "P11", "P12", "P22", "mu_p_est",
)  # fmt: skip


def _append(rows, plant: Plant, pst, y: float, out, cmd: float, res, obs: tuple[float, ...]) -> None:
    r_w = plant.cfg.vehicle.r_w
    vals = (
        plant.t(pst), r_w * pst.x1, pst.x1, pst.x2, plant.slip(pst), out.slip_target, cmd,
        res.brake_mean_nm, out.s, plant.mu(pst), res.mu_peak, pst.distance_m, y, r_w * out.estimate.x1,
        out.estimate.x1, out.slip_est, out.k_gain, float(out.saturated), float(out.mode), float(res.substeps), out.estimate.x2, *obs,
    )  # fmt: skip
    for name, v in zip(_ROW, vals):
        rows[name].append(v)
