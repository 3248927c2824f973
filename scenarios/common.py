"""The scenario sections both nodes read: the run's timing and the vehicle's data.

The plant integrates with the true data of ``[vehicle]``, ``[tyre]``, ``[road]``,
``[actuator]`` and ``[sensor]``; the ECU reads the same tables through ``ecu_belief``, its
calibration: an ``[ecu.<table>]`` key there wins over the plant's, so a car heavier than
the ECU assumes is ``[vehicle] M_v = "1950 kg"`` with ``[ecu.vehicle] M_v = "1500 kg"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .reader import Document, ScenarioError, Section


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


# Burckhardt's surfaces (c1, c2, c3) of mu = c1 (1 - exp(-c2 |lambda|)) - c3 |lambda|: M.
# Burckhardt, "Fahrwerktechnik: Radschlupf-Regelsysteme", Vogel, 1993, as tabulated in U.
# Kiencke and L. Nielsen, "Automotive Control Systems", Springer, 2nd ed. 2005, Table 7.1.
BURCKHARDT_COEFFS: dict[str, tuple[float, float, float]] = {
    "dry": (1.2801, 23.99, 0.52),  # dry asphalt
    "wet": (0.857, 33.822, 0.347),  # wet asphalt
    "snow": (0.1946, 94.129, 0.0646),
    "ice": (0.05, 306.39, 0.001),
}


def burckhardt_peak(c1: float, c2: float, c3: float) -> tuple[float, float]:
    """(slip, mu) of the curve's maximum, where c1 c2 exp(-c2 lambda) = c3."""
    lam = 1.0 if c3 <= 0 else min(1.0, math.log(c1 * c2 / c3) / c2)
    return lam, c1 * (1.0 - math.exp(-c2 * lam)) - c3 * lam


@dataclass(frozen=True, slots=True)
class TyreData:
    """[tyre]: the curve's family ("paper" or "burckhardt"), the paper curve's peak slip
    lambda_p, or Burckhardt's coefficients (c1, c2, c3) and the surface's name."""

    model: str
    lambda_p: float = 0.0
    surface: str = ""
    coeffs: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def natural_peak(self) -> float | None:
        """A Burckhardt curve's own peak adhesion (the road's default); None for the paper's."""
        return burckhardt_peak(*self.coeffs)[1] if self.model == "burckhardt" else None

    @property
    def peak_slip(self) -> float:
        """|lambda| of the curve's maximum."""
        return self.lambda_p if self.model == "paper" else burckhardt_peak(*self.coeffs)[0]


@dataclass(frozen=True, slots=True)
class RoadData:
    """[road]: the base peak adhesion, patches (start, end, peak) by "time" [s] or "distance" [m]."""

    mu_peak: float
    by: str = "time"
    segments: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True, slots=True)
class ActuatorData:
    """[actuator]: saturation T_max [N m], first-order lag tau [s], dead time [s] (the
    request reaches the brake this late: valve switching and the pressure wave in the
    line) and rate limit [N m/s] (inf: none)."""

    T_max: float
    tau_s: float = 0.0
    dead_time_s: float = 0.0
    rate_nm_per_s: float = math.inf


@dataclass(frozen=True, slots=True)
class SensorData:
    """[sensor]: tone-wheel teeth (0: ideal), edge timer step [s], Gaussian noise [rad/s],
    the speed below which no edge is seen [rad/s], the drop-out time [s] and the reference
    ground-speed sensor's noise [m/s]."""

    teeth: int = 0
    timer_resolution_s: float = 1e-6
    noise_std_radps: float = 0.0
    min_detect_radps: float = 0.0
    dropout_timeout_s: float = 0.05
    ref_speed_noise_std_mps: float = 0.0


def read_tyre(doc: Document) -> TyreData:
    sec = doc.section("tyre")
    model = sec.choice("model", ("paper", "burckhardt"))
    if model == "paper":
        data = TyreData(model, lambda_p=sec.number("lambda_p", min=0.01, max=1.0))
    else:
        surface = sec.choice("surface", (*BURCKHARDT_COEFFS, "custom"))
        if surface == "custom":
            coeffs = (sec.number("c1", positive=True), sec.number("c2", positive=True), sec.number("c3", min=0.0))
        else:
            coeffs = BURCKHARDT_COEFFS[surface]
        data = TyreData(model, surface=surface, coeffs=coeffs)
    sec.done()
    return data


def read_road(doc: Document, tyre: TyreData) -> RoadData:
    sec = doc.section("road")
    by = sec.choice("by", ("time", "distance"), "time")
    unit = "s" if by == "time" else "m"
    base = sec.number("mu_peak", tyre.natural_peak, positive=True, max=2.0)
    segments = []
    for seg in sec.subtables("segment"):
        start = seg.quantity("start", unit, min=0.0)
        end = seg.quantity("end", unit, min=0.0)
        if end <= start:
            raise seg.error("end", f"must be after start ({start:g} {unit})")
        segments.append((start, end, seg.number("mu_peak", positive=True, max=2.0)))
        seg.done()
    sec.done()
    return RoadData(base, by, tuple(segments))


def read_actuator(doc: Document) -> ActuatorData:
    sec = doc.section("actuator")
    data = ActuatorData(
        T_max=sec.quantity("T_max", "N*m", positive=True),
        tau_s=sec.quantity("tau", "s", 0.0, min=0.0, max=1.0),
        dead_time_s=sec.quantity("dead_time", "s", 0.0, min=0.0, max=0.1),
        rate_nm_per_s=sec.quantity("rate_limit", "N*m/s", math.inf, positive=True),
    )
    sec.done()
    return data


def read_sensor(doc: Document) -> SensorData:
    sec = doc.section("sensor")
    data = SensorData(
        teeth=sec.integer("teeth", 0, min=0, max=1000),
        timer_resolution_s=sec.quantity("timer_resolution", "s", 1e-6, positive=True),
        noise_std_radps=sec.quantity("noise_std", "rad/s", 0.0, min=0.0),
        min_detect_radps=sec.quantity("min_detect_speed", "rad/s", 0.0, min=0.0),
        dropout_timeout_s=sec.quantity("dropout_timeout", "s", 0.05, positive=True),
        ref_speed_noise_std_mps=sec.quantity("ref_speed_noise_std", "m/s", 0.0, min=0.0),
    )
    sec.done()
    return data


# The plant's tables the ECU may be calibrated differently for: [ecu.<name>].
BELIEF_TABLES = ("vehicle", "tyre", "road", "actuator", "sensor")


@dataclass(frozen=True)
class _BeliefDocument(Document):
    """A document whose calibrated tables are read under their [ecu.<name>] names."""

    calibrated: tuple[str, ...] = ()

    def section(self, name: str) -> Section:
        sec = super().section(name)
        if name in self.calibrated:
            sec.name = f"ecu.{name}"
        return sec


def ecu_belief(doc: Document) -> Document:
    """The scenario as the ECU is calibrated: each [ecu.<table>] key over the plant's
    [<table>] (a key absent there is the plant's value). The ECU reads these tables from
    this view only, so it knows nothing of the truth beyond what its calibration repeats."""
    ecu = doc.data.get("ecu", {})
    data = dict(doc.data)
    changed = []
    if isinstance(ecu, dict):
        for name in BELIEF_TABLES:
            sub = ecu.get(name)
            if sub is None:
                continue
            if not isinstance(sub, dict):
                raise ScenarioError(f"{doc.where}: [ecu] {name}: must be a table")
            base = doc.data.get(name, {})
            data[name] = {**(base if isinstance(base, dict) else {}), **sub}
            changed.append(name)
    return _BeliefDocument(doc.path, data, doc.overrides, tuple(changed))
