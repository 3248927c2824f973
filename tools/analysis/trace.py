"""The run trace: one row per ECU period, written as ``trace.csv``.

Its columns are the nodes' record columns marked ``trace`` (``plant_emulator.record``,
then ``ecu.record``): row k holds the plant's state at t_k, the brake torque applied over
[t_k, t_k + T), and what the ECU computed for period k. Slip is negative while braking;
brake torques are >= 0.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ecu import record as ecu_record
from plant_emulator import record as plant_record

# Column -> meaning: the plant's trace columns, then the ECU's, as their records define them.
PLANT_TRACE: tuple[str, ...] = tuple(c.name for c in plant_record.COLUMNS if c.trace)
ECU_TRACE: tuple[str, ...] = tuple(c.name for c in ecu_record.COLUMNS if c.trace)
COLUMNS: dict[str, str] = {c.name: c.meaning for c in (*plant_record.COLUMNS, *ecu_record.COLUMNS) if c.trace}


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """Write the trace with full float precision (repr), so traces compare to 1e-12."""
    names = list(columns)
    n = len(next(iter(columns.values()))) if columns else 0
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        cols = [columns[c] for c in names]
        for i in range(n):
            w.writerow([repr(float(col[i])) for col in cols])


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as fh:
        r = csv.reader(fh)
        names = next(r)
        rows = [[float(x) for x in row] for row in r]
    data = np.array(rows, dtype=float).reshape(len(rows), len(names))
    return {n: data[:, i] for i, n in enumerate(names)}
