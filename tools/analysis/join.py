"""Joining what the nodes recorded into one trace with the columns of ``abs-bench sim``.

The plant records its ground truth every period and the ECU what it computed for each
WheelSpeed it answered; both carry the 16-bit sequence number (``dbc.unwrap``). A period
the ECU did not answer gets NaN in the ECU's columns.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dbc import read_record, unwrap
from tools.errors import BenchError

from .trace import ECU_TRACE, PLANT_TRACE


def load_record(path: Path, who: str, required: bool = True) -> tuple[dict[str, np.ndarray], dict]:
    """A node's record (columns, metadata); a missing ECU record is empty when not required
    (an ECU killed before its first period), a missing plant record is an error."""
    try:
        return read_record(path)
    except (OSError, ValueError, KeyError) as exc:
        if not required:
            return {}, {}
        raise BenchError(f"{path}: the {who}'s record is missing or unreadable ({exc})") from None


def rows_as_columns(rows: list, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """A node's in-memory rows (``shell.rows``) as its record's columns."""
    data = np.array(rows, dtype=float).reshape(len(rows), len(names))
    return {c: data[:, i] for i, c in enumerate(names)}


def join(plant: dict[str, np.ndarray], ecu: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One row per plant period: the plant's trace columns, then the ECU's answer to it."""
    n = len(plant["t_s"])
    k = unwrap(plant["seq"])
    useq = unwrap(ecu["seq"]) if len(ecu.get("seq", [])) else np.zeros(0, dtype=np.int64)
    idx = np.full(n, -1, dtype=np.int64)
    if useq.size and n:
        pos = {int(s): i for i, s in enumerate(useq)}  # the last answer to a seq wins
        idx = np.array([pos.get(int(s), -1) for s in k], dtype=np.int64)
    cols: dict[str, np.ndarray] = {name: np.asarray(plant[name], dtype=float) for name in PLANT_TRACE}
    ok = idx >= 0
    for name in ECU_TRACE:
        src = np.asarray(ecu[name], dtype=float) if name in ecu else np.zeros(0)
        col = np.full(n, np.nan)
        if src.size:
            col[ok] = src[idx[ok]]
        cols[name] = col
    return cols
