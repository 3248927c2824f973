"""The scenario sections both nodes read: the run's timing and the vehicle's data.

The plant integrates with the true vehicle data; the ECU is calibrated with the same
data sheet and knows it only within bounds (App. A), so both read ``[vehicle]``.
"""

from __future__ import annotations

from dataclasses import dataclass

from .reader import Document


@dataclass(frozen=True, slots=True)
class RunConfig:
    """Timing of a run: the ECU period, the end time and the speed that ends a stop."""

    period_s: float
    end_time_s: float
    stop_speed_mps: float  # slip is undefined at standstill (eq. 3), so a stop ends below this
    description: str = ""


@dataclass(frozen=True, slots=True)
class VehicleData:
    """One-wheel model parameters (Table I, eqs. 1-8), SI units.

    J_w: wheel moment of inertia [kg m^2]; r_w: wheel radius [m]; M_v: vehicle mass [kg];
    N_w: number of wheels sharing the braking; N_v: normal force on one wheel [N];
    C_v: wind-drag coefficient, F_v = C_v v^2 [kg/m]; g: gravity [m/s^2];
    F_w_per_radps: wheel viscous friction, F_w = F_w_per_radps * w_w [N s/rad].
    """

    J_w: float
    r_w: float
    M_v: float
    N_w: int
    N_v: float
    C_v: float
    g: float
    F_w_per_radps: float = 0.0

    @property
    def b1N(self) -> float:
        """b1N = N_w N_v / (M_v r_w), eq. (8) [1/s^2]."""
        return self.N_w * self.N_v / (self.M_v * self.r_w)

    @property
    def b2N(self) -> float:
        """b2N = r_w N_v / J_w, eq. (8) [1/s^2]."""
        return self.r_w * self.N_v / self.J_w

    @property
    def b3(self) -> float:
        """b3 = 1 / J_w, eq. (8) [1/(kg m^2)]."""
        return 1.0 / self.J_w

    @property
    def f1_coeff(self) -> float:
        """f1(x1) = f1_coeff * x1^2 = C_v r_w x1^2 / M_v, eq. (8) [1/rad]."""
        return self.C_v * self.r_w / self.M_v


MIN_PERIOD_S = 1e-4  # 100 us: below that no Python node answers in time, and the nodes' allocations grow
MAX_PERIODS = 1_000_000  # 1000 s at 1 ms: a stop takes seconds, a soak repeats stops


def read_run(doc: Document) -> RunConfig:
    sec = doc.section("run")
    cfg = RunConfig(
        period_s=sec.quantity("period", "s", 1e-3, min=MIN_PERIOD_S, max=0.1),
        end_time_s=sec.quantity("end_time", "s", positive=True),
        stop_speed_mps=sec.quantity("stop_speed", "m/s", 0.5, positive=True),
        description=sec.text("description"),
    )
    periods = cfg.end_time_s / cfg.period_s
    if periods > MAX_PERIODS:  # the nodes allocate per period (noise, records): refuse before they try
        raise sec.error("end_time", f"{cfg.end_time_s:g} s is {periods:.3g} periods of {cfg.period_s:g} s; "
                                    f"at most {MAX_PERIODS:,} periods")  # fmt: skip
    sec.done()
    return cfg


def read_vehicle(doc: Document) -> VehicleData:
    sec = doc.section("vehicle")
    M_v = sec.quantity("M_v", "kg", positive=True)
    N_w = sec.integer("N_w", min=1, max=16)
    g = sec.quantity("g", "m/s^2", 9.81, positive=True)
    # Equal load on every wheel unless the file says otherwise (then deceleration = mu g).
    N_v = sec.quantity("N_v", "N", M_v * g / N_w, positive=True)
    data = VehicleData(
        J_w=sec.quantity("J_w", "kg*m^2", positive=True),
        r_w=sec.quantity("r_w", "m", positive=True),
        M_v=M_v,
        N_w=N_w,
        N_v=N_v,
        C_v=sec.quantity("C_v", "kg/m", 0.0, min=0.0),
        g=g,
        F_w_per_radps=sec.quantity("F_w", "N*s/rad", 0.0, min=0.0),
    )
    sec.done()
    return data
