"""The run trace: one row per ECU period, written as ``trace.csv``.

Row k holds the plant's state at t_k and the brake torque applied over [t_k, t_k + T).
Slip is negative while braking; brake torques are >= 0.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

# Column -> meaning. The first block is the contract of ``abs-bench sim`` and ``run``.
COLUMNS: dict[str, str] = {
    "t_s": "time t_k [s]",
    "v_mps": "true vehicle speed [m/s]",
    "omega_v_radps": "true vehicle angular speed x1 = v / r_w [rad/s]",
    "omega_w_radps": "true wheel angular speed x2 [rad/s]",
    "slip": "true wheel slip (eq. 3)",
    "slip_target": "desired slip lambda_d",
    "brake_torque_cmd_nm": "the ECU's brake torque request for [t_k, t_k + T) [N m]",
    "brake_torque_nm": "brake torque applied at the wheel, mean over [t_k, t_k + T) [N m]",
    "s": "sliding variable s = slip_est - slip_target (eq. 16), as the ECU sees it",
    "mu": "true adhesion coefficient",
    "mu_peak_road": "the road's peak adhesion at t_k",
    "distance_m": "travelled distance [m]",
    "omega_w_meas_radps": "measured wheel speed, as the ECU receives it [rad/s]",
    "v_est_mps": "the ECU's vehicle-speed estimate [m/s]",
    "omega_v_est_radps": "the ECU's estimate of x1 [rad/s]",
    "slip_est": "the ECU's slip estimate",
    "k_gain": "switching gain k of eq. (20) as used [1/s]",
    "saturated": "1 when the request was clipped at 0 or its limit",
    "mode": "ECU mode: 0 passive, 1 ABS active, 2 fallback",
    "substeps": "RK4 substeps the plant took in this period",
    "omega_w_est_radps": "the ECU's estimate of x2 [rad/s] (the measurement with state feedback)",
    "P11": "EKF covariance of x1 [(rad/s)^2] (NaN for other feedback)",
    "P12": "EKF covariance of x1 and x2 [(rad/s)^2]",
    "P22": "EKF covariance of x2 [(rad/s)^2]",
    "mu_p_est": "the sliding observer's estimate of the road's peak adhesion (NaN for other feedback)",
}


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
