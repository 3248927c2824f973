"""The plant's record: its ground truth every period, unscaled (the frames carry scaled,
quantised signals).

These columns, with the ECU's (``ecu.record``), are the one definition of the run's
trace: the ones marked ``trace`` go into ``trace.csv``. Row k holds the state at t_k and
the brake torque over [t_k, t_k + T); slip is negative while braking, torques >= 0.
"""

from __future__ import annotations

from dbc import Column

from .plant import Measurement, PeriodResult, Plant, PlantState

COLUMNS: tuple[Column, ...] = (
    Column("seq", "the period's sequence number on the bus (16 bits)", trace=False),
    Column("t_s", "time t_k [s]"),
    Column("v_mps", "true vehicle speed [m/s]"),
    Column("omega_v_radps", "true vehicle angular speed x1 = v / r_w [rad/s]"),
    Column("omega_w_radps", "true wheel angular speed x2 [rad/s]"),
    Column("slip", "true wheel slip (eq. 3)"),
    Column("mu", "true adhesion coefficient"),
    Column("mu_peak_road", "the road's peak adhesion at t_k"),
    Column("distance_m", "travelled distance [m]"),
    Column("omega_w_sent_radps", "the wheel speed the sensor frame carried, before bus scaling [rad/s]", trace=False),
    Column("v_ref_mps", "the reference ground speed sent [m/s]", trace=False),
    Column("brake_demand_nm", "the driver's brake demand sent [N m]", trace=False),
    Column("brake_torque_cmd_nm", "the brake torque request latched for [t_k, t_k + T) [N m]"),
    Column("brake_torque_nm", "brake torque applied at the wheel, mean over [t_k, t_k + T) [N m]"),
    Column("substeps", "RK4 substeps the plant took in this period"),
    Column("cmd_received", "1 when a BrakeCmd was latched for this period", trace=False),
    Column("cmd_late", "1 when it answered an earlier period (real time)", trace=False),
    Column("cmd_age_periods", "periods from the one the applied request answers to this one (0: its own; "
                              "NaN: the driver's demand applied)", trace=False),
)  # fmt: skip


def row(plant: Plant, seq: int, st: PlantState, meas: Measurement, request_nm: float, res: PeriodResult,
        received: bool, late: bool, cmd_age_periods: float) -> list[float]:  # fmt: skip
    """One row of ``COLUMNS``: period k's state ``st`` at t_k and what [t_k, t_k + T) gave."""
    return [
        float(seq), plant.t(st), plant.cfg.vehicle.r_w * st.x1, st.x1, st.x2, plant.slip(st), plant.mu(st),
        res.mu_peak, st.distance_m, meas.omega_w_radps, meas.v_ref_mps, meas.brake_demand_nm, request_nm,
        res.brake_mean_nm, float(res.substeps), float(received), float(late), cmd_age_periods,
    ]  # fmt: skip
