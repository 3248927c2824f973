"""The per-run figures a sweep records, by name: one registry, ``METRICS``.

Each metric is a function of the run's trace (the columns of ``abs-bench sim``) and a
``RunInfo`` (what the run's configuration says), returning a float; NaN where the figure
does not exist for that run (a stop distance of a run that did not stop). Each says
which way is worse, so that summaries and heat maps can show the worst case.

The stop distance and its ratio to the physical limit with drag come from
``tools.analysis.summary.summarise``, the figures of ``summary.json``; the wheel lock, the
slip error and the adhesion utilisation from ``tools.analysis.metrics``, the definitions
``abs-bench verify`` judges by (the README's "Verification catalogue").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from plant_emulator.road import RoadProfile
from tools.analysis import metrics as catalogue
from tools.analysis.summary import summarise

LOCK_SLIP = catalogue.LOCK_SLIP

Columns = dict[str, np.ndarray]


@dataclass
class RunInfo:
    """What a metric may know of a run besides its trace: the configuration's figures."""

    stopped: bool  # ended below the stop speed, not at the end time
    period_s: float
    road: RoadProfile  # the road's peak adhesion, by time or distance
    g: float
    drag_per_mass: float  # C_v / M_v [1/m]
    T_max: float
    phi: float
    catalogue_test: str | None = None  # the catalogue test this run is, if any
    cache: dict[str, Any] = field(default_factory=dict)

    def summary(self, cols: Columns) -> dict[str, Any]:
        """``summarise``'s figures of this run, computed once."""
        if "summary" not in self.cache:
            self.cache["summary"] = summarise(cols, period_s=self.period_s, phi=self.phi, road=self.road, g=self.g,
                                              T_max=self.T_max, stopped=self.stopped,
                                              drag_per_mass=self.drag_per_mass)  # fmt: skip
        return self.cache["summary"]


@dataclass(frozen=True)
class Metric:
    """A named per-run figure: the function, its unit, which way is worse, one line of meaning."""

    name: str
    fn: Callable[[Columns, RunInfo], float]
    unit: str
    worse: str  # "high" or "low"
    doc: str


def _float(x: Any) -> float:
    return float("nan") if x is None else float(x)


def stopped(cols: Columns, info: RunInfo) -> float:
    return 1.0 if info.stopped else 0.0


def stop_distance_m(cols: Columns, info: RunInfo) -> float:
    return _float(info.summary(cols)["stop_distance_m"])


def stop_ratio(cols: Columns, info: RunInfo) -> float:
    return _float(info.summary(cols)["stop_distance_ratio_with_drag"])


def max_lock_s_above_15kmh(cols: Columns, info: RunInfo) -> float:
    """The longest wheel lock while v > 15 km/h (``tools.analysis.metrics.max_lock_s``)."""
    return catalogue.max_lock_s(cols)


def slip_rms(cols: Columns, info: RunInfo) -> float:
    """RMS of slip - slip_target while the ABS is active above 1 m/s (``tools.analysis.metrics.slip_rms``)."""
    return catalogue.slip_rms(cols)


def epsilon(cols: Columns, info: RunInfo) -> float:
    """Adhesion utilisation z_AL / k_M (R13-H Annex 6), k_M the road's peak over the braking
    from 45 to 15 km/h: defined for a run that brakes through 45 -> 15 km/h on one peak, as
    the catalogue's adhesion-utilisation tests do (from 55 km/h); NaN for others (a road
    whose peak changes in that stretch has no one k_M)."""
    return catalogue.adhesion_utilisation(cols, info.g, catalogue.road_peak_over(cols, info.road))


METRICS: dict[str, Metric] = {m.name: m for m in (
    Metric("stopped", stopped, "1", "low", "1 if the car ended below the stop speed, 0 if the end time came first"),
    Metric("stop_distance_m", stop_distance_m, "m", "high", "distance to the stop (NaN when not stopped)"),
    Metric("stop_ratio", stop_ratio, "1", "high",
           "stop distance over the physical limit with drag on the road's profile, ln(1 + c v0^2 / (mu_p g)) / (2 c) "
           "on a uniform road, c = C_v / M_v"),
    Metric("max_lock_s_above_15kmh", max_lock_s_above_15kmh, "s", "high",
           f"longest wheel lock (slip <= {LOCK_SLIP}) while v > 15 km/h"),
    Metric("slip_rms", slip_rms, "1", "high", "RMS of slip - slip_target while the ABS is active (mode 1)"),
    Metric("epsilon", epsilon, "1", "low",
           "adhesion utilisation z_AL / k_M (R13-H Annex 6): the braking rate from 45 to 15 km/h over the road's "
           "peak there"),
)}  # fmt: skip


def evaluate(names: tuple[str, ...], cols: Columns, info: RunInfo) -> dict[str, float]:
    """The named metrics of one run."""
    return {n: METRICS[n].fn(cols, info) for n in names}
