"""Joining what the nodes recorded into one trace with the columns of ``abs-bench sim``.

The plant records its ground truth every period and the ECU what it computed for each
WheelSpeed it answered; both carry the 16-bit sequence number, unwrapped here. A period
the ECU did not answer gets NaN in the ECU's columns.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dbc import read_record

from tools.errors import BenchError

PLANT_COLUMNS = ("t_s", "v_mps", "omega_v_radps", "omega_w_radps", "slip", "mu", "mu_peak_road", "distance_m",
                 "brake_torque_cmd_nm", "brake_torque_nm", "substeps")  # fmt: skip
ECU_COLUMNS = ("slip_target", "s", "omega_w_meas_radps", "v_est_mps", "omega_v_est_radps", "slip_est", "k_gain",
               "saturated", "mode", "omega_w_est_radps", "P11", "P12", "P22", "mu_p_est")  # fmt: skip
# The order of ``abs-bench sim``'s trace.csv.
ORDER = ("t_s", "v_mps", "omega_v_radps", "omega_w_radps", "slip", "slip_target", "brake_torque_cmd_nm",
         "brake_torque_nm", "s", "mu", "mu_peak_road", "distance_m", "omega_w_meas_radps", "v_est_mps",
         "omega_v_est_radps", "slip_est", "k_gain", "saturated", "mode", "substeps", "omega_w_est_radps", "P11", "P12", "P22",
         "mu_p_est")  # fmt: skip


def unwrap16(seq: np.ndarray) -> np.ndarray:
    """Sequence numbers in recording order, unwrapped past 65535 -> 0."""
    if seq.size == 0:
        return seq.astype(np.int64)
    d = np.mod(np.diff(seq.astype(np.int64)), 65536)
    d[d > 32768] -= 65536  # a step back (a repeat) stays a step back
    return np.concatenate(([int(seq[0])], int(seq[0]) + np.cumsum(d)))


def load_record(path: Path, who: str, required: bool = True) -> tuple[dict[str, np.ndarray], dict]:
    """A node's record (columns, metadata); a missing ECU record is empty when not required
    (an ECU killed before its first period), a missing plant record is an error."""
    try:
        return read_record(path)
    except (OSError, ValueError, KeyError) as exc:
        if not required:
            return {}, {}
        raise BenchError(f"{path}: the {who}'s record is missing or unreadable ({exc})") from None


def join(plant: dict[str, np.ndarray], ecu: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One row per plant period, in the order of the offline trace."""
    n = len(plant["t_s"])
    k = unwrap16(plant["seq"]) if n else np.zeros(0, dtype=np.int64)
    useq = unwrap16(ecu["seq"]) if len(ecu.get("seq", [])) else np.zeros(0, dtype=np.int64)
    idx = np.full(n, -1, dtype=np.int64)
    if useq.size and n:
        pos = {int(s): i for i, s in enumerate(useq)}  # the last answer to a seq wins
        idx = np.array([pos.get(int(s), -1) for s in k], dtype=np.int64)
    cols: dict[str, np.ndarray] = {}
    for name in ORDER:
        if name in PLANT_COLUMNS:
            cols[name] = np.asarray(plant[name], dtype=float)
        else:
            src = np.asarray(ecu[name], dtype=float) if name in ecu else np.zeros(0)
            col = np.full(n, np.nan)
            ok = idx >= 0
            if src.size:
                col[ok] = src[idx[ok]]
            cols[name] = col
    return cols
