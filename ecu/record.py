"""The ECU's record: what it computed each period, one row per WheelSpeed answered (its
measurement log, as a calibration tool's DAQ list records it).

These columns, with the plant's (``plant_emulator.record``), are the one definition of
the run's trace: the ones marked ``trace`` go into ``trace.csv``.
"""

from __future__ import annotations

from dbc import Column

from .core import EcuInput, EcuOutput, EcuState
from .observer import internals

COLUMNS: tuple[Column, ...] = (
    Column("seq", "WheelSpeed sequence number this row answers (16 bits)", trace=False),
    Column("t_s", "the period's time t_k from the unwrapped sequence [s]", trace=False),
    Column("omega_w_meas_radps", "measured wheel speed, as the ECU receives it [rad/s]"),
    Column("v_ref_mps", "reference ground speed received (NaN: none) [m/s]", trace=False),
    Column("brake_demand_nm", "the driver's brake demand received [N m]", trace=False),
    Column("brake_torque_ecu_nm", "the brake torque the ECU requested [N m]", trace=False),
    Column("slip_target", "desired slip lambda_d"),
    Column("s", "sliding variable s = slip_est - slip_target (eq. 16), as the ECU sees it"),
    Column("slip_est", "the ECU's slip estimate"),
    Column("v_est_mps", "the ECU's vehicle-speed estimate [m/s]"),
    Column("omega_v_est_radps", "the ECU's estimate of x1 [rad/s]"),
    Column("k_gain", "switching gain k of eq. (20) as used [1/s]"),
    Column("saturated", "1 when the request was clipped at 0 or its limit"),
    Column("mode", "ECU mode: 0 passive, 1 ABS active, 2 fallback"),
    Column("omega_w_est_radps", "the ECU's estimate of x2 [rad/s] (the measurement with state feedback)"),
    Column("P11", "EKF covariance of x1 [(rad/s)^2] (NaN for other feedback)"),
    Column("P12", "EKF covariance of x1 and x2 [(rad/s)^2]"),
    Column("P22", "EKF covariance of x2 [(rad/s)^2]"),
    Column("mu_p_est", "the sliding observer's estimate of the road's peak adhesion (NaN for other feedback)"),
    Column("handle_us", "from reading the WheelSpeed to sending the BrakeCmd (lockstep in one process: the step) [us]",
           trace=False),
)  # fmt: skip


def row(seq: int, t_s: float, inp: EcuInput, out: EcuOutput, st: EcuState, r_w: float,
        handle_us: float) -> list[float]:  # fmt: skip
    """One row of ``COLUMNS``: the period's input, output and observer internals."""
    p11, p12, p22, mu_p = internals(st.observer)
    est = out.estimate
    v_ref = inp.v_ref_mps
    return [
        float(seq), t_s, inp.omega_w_radps, v_ref if v_ref is not None else float("nan"),
        inp.brake_demand_nm, out.brake_torque_nm, out.slip_target, out.s, out.slip_est, est.x1 * r_w,
        est.x1, out.k_gain, float(out.saturated), float(out.mode), est.x2, p11, p12, p22, mu_p, handle_us,
    ]  # fmt: skip
