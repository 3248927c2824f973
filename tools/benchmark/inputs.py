"""Realistic ECU inputs: what an offline run (``tools.sim.offline.simulate``) fed its ECU core.

The offline loop rounds every value it hands the ECU through the bus quantiser, in a fixed
order per period (wheel speed, brake demand, reference speed, then the torque request
back), so a quantiser that also records gives exactly the inputs of every step, without a
second copy of the loop. Sensor validity is not rounded; in the offline loop the only way to
FALLBACK is an invalid sensor, so it is read back from the trace's mode column.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ecu.core import EcuInput, EcuMode
from scenarios.reader import Document
from tools.sim.offline import OfflineRun, bus_quantiser, simulate


@dataclass(frozen=True)
class OfflineInputs:
    """One offline run's ECU inputs, one entry per period (SI units, as on the bus)."""

    run: OfflineRun
    y0_radps: float  # the first wheel speed, from which the ECU's state starts
    omega_w_radps: np.ndarray
    sensor_ok: np.ndarray  # bool
    brake_demand_nm: np.ndarray
    v_ref_mps: np.ndarray

    def __len__(self) -> int:
        return len(self.omega_w_radps)

    def ecu_inputs(self) -> list[EcuInput]:
        """The periods as ``EcuInput`` tuples, in order."""
        return [EcuInput(float(y), bool(ok), float(d), float(v))
                for y, ok, d, v in zip(self.omega_w_radps, self.sensor_ok, self.brake_demand_nm, self.v_ref_mps)]  # fmt: skip


def offline_inputs(doc: Document, seed: int = 0) -> OfflineInputs:
    """Run ``doc`` offline with the bus quantiser and return the inputs its ECU saw."""
    seen: dict[str, list[float]] = {"wheel_speed": [], "brake_demand": [], "v_ref": [], "torque_request": []}
    q = bus_quantiser()

    def recording(what: str, value: float) -> float:
        out = q(what, value)
        seen[what].append(out)
        return out

    run = simulate(doc, quantiser=recording, seed=seed)
    n = len(run.columns["t_s"])
    y = seen["wheel_speed"]  # y0 first, then one per period
    return OfflineInputs(
        run=run,
        y0_radps=y[0],
        omega_w_radps=np.asarray(y[1 : n + 1]),
        sensor_ok=run.columns["mode"] != float(EcuMode.FALLBACK),
        brake_demand_nm=np.asarray(seen["brake_demand"][:n]),
        v_ref_mps=np.asarray(seen["v_ref"][:n]),
    )
