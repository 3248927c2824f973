"""The verification catalogue: regulation-style braking tests with verdicts.

Modelled on UN ECE Regulation No. 13-H, Annex 6 (adhesion utilisation, no wheel lock,
adhesion jumps) and the NHTSA light-vehicle ABS tests of FMVSS No. 135 (stopping distance;
a wheel lock above 15 km/h allowed only for 0.1 s). The criteria, precisely, with their
sources: README, "Verification catalogue". Each test is a built-in scenario plus
``--set`` overrides (so the same test runs offline, in lockstep or as processes on a
bus) and a check over the trace with ``tools.analysis.metrics``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from plant_emulator.plant import PlantConfig
from scenarios.common import BURCKHARDT_COEFFS, burckhardt_peak

from tools.analysis import metrics

Trace = dict[str, np.ndarray]

HIGH = "wet"  # R13-H's high-adhesion surface, about 0.8: Burckhardt's wet asphalt peaks at 0.801
LOW = "snow"  # the low-adhesion surface, at most 0.3: Burckhardt's snow peaks at 0.190
JUMP_AT_S = 0.5  # the jump comes after half a second on the first surface
EPSILON_MIN = 0.75  # R13-H Annex 6, 5.2: epsilon >= 0.75
STOP_RATIO_MAX = 1.05  # our target: within 5 % of the physical limit with drag
RISE_TIME_MAX_S = 0.5  # low to high: the deceleration reaches 75 % of the high surface's within 0.5 s
RISE_FRACTION = 0.75


def peak(surface: str) -> float:
    return burckhardt_peak(*BURCKHARDT_COEFFS[surface])[1]


@dataclass(frozen=True)
class Verdict:
    value: float
    limit: float
    unit: str
    passed: bool


@dataclass(frozen=True)
class CatalogueTest:
    """A test: its name, a built-in scenario with overrides, and the check of its trace."""

    name: str
    scenario: str
    sets: tuple[str, ...]
    check: Callable[[Trace, PlantConfig], Verdict]
    what: str


# Every catalogue run: the sliding observer (an ABS measures wheel speed only) and a
# full-force application (the driver's demand at the brake's limit) from t = 0.
COMMON = ('observer.feedback="sliding"', 'driver.brake_demand="2500 N m"')


def _surface(surface: str) -> tuple[str, ...]:
    return ('tyre.model="burckhardt"', f'tyre.surface="{surface}"')


def _kmh(v: float) -> str:
    return f'"{v:g} km/h"'


def _epsilon(trace: Trace, cfg: PlantConfig) -> Verdict:
    eps = metrics.adhesion_utilisation(trace, cfg.vehicle.g, cfg.road.mu_peak)
    return Verdict(eps, EPSILON_MIN, "-", bool(eps >= EPSILON_MIN))


def _no_lock(after_s: float) -> Callable[[Trace, PlantConfig], Verdict]:
    def check(trace: Trace, cfg: PlantConfig) -> Verdict:
        lock = metrics.max_lock_s(trace, after_s=after_s)
        ok = lock <= metrics.LOCK_TOLERANCE_S and metrics.stopped(trace, 4.2)
        return Verdict(lock, metrics.LOCK_TOLERANCE_S, "s", bool(ok))

    return check


def _rise(trace: Trace, cfg: PlantConfig) -> Verdict:
    level = RISE_FRACTION * peak(HIGH) * cfg.vehicle.g
    t = metrics.decel_rise_time_s(trace, JUMP_AT_S, level)
    ok = t == t and t <= RISE_TIME_MAX_S and metrics.max_lock_s(trace, after_s=JUMP_AT_S) <= metrics.LOCK_TOLERANCE_S
    return Verdict(t, RISE_TIME_MAX_S, "s", bool(ok))


def _stop(trace: Trace, cfg: PlantConfig) -> Verdict:
    veh = cfg.vehicle
    limit = metrics.limit_on_road_m(cfg.v0_mps, cfg.road, veh.g, veh.C_v / veh.M_v)  # a --set patch counts
    ratio = metrics.stop_ratio(trace, limit)
    ok = ratio <= STOP_RATIO_MAX and metrics.stopped(trace, 0.5)
    return Verdict(ratio, STOP_RATIO_MAX, "x limit", bool(ok))


def _jump(first: str, second: str, v_jump_kmh: float) -> tuple[str, ...]:
    # Start so that the jump at JUMP_AT_S comes near v_jump: the first surface at about
    # its peak for half a second.
    v0 = v_jump_kmh / 3.6 + 0.95 * peak(first) * 9.81 * JUMP_AT_S
    return (*_surface(first), f'initial.v0="{v0:.2f} m/s"', 'run.end_time="30 s"', 'road.by="time"',
            f"road.mu_peak={peak(first):.3f}",
            f'road.segment=[{{start = "{JUMP_AT_S} s", end = "1000 s", mu_peak = {peak(second):.3f}}}]')  # fmt: skip


def catalogue() -> tuple[CatalogueTest, ...]:
    tests: list[CatalogueTest] = []
    for tag, surface in (("high", HIGH), ("low", LOW)):
        tests.append(CatalogueTest(
            f"adhesion_utilisation_{tag}", "dry",
            (*COMMON, *_surface(surface), f"initial.v0={_kmh(55)}", 'run.end_time="15 s"'),
            _epsilon, f"epsilon = z_AL / k_M from 55 km/h on {surface} (k_M {peak(surface):.3f})"))  # fmt: skip
    for tag, surface in (("high", HIGH), ("low", LOW)):
        for v in (40, 120):
            tests.append(CatalogueTest(
                f"no_lock_{tag}_{v}kmh", "dry",
                (*COMMON, *_surface(surface), f"initial.v0={_kmh(v)}", 'run.end_time="30 s"'),
                _no_lock(0.0), f"longest lock above 15 km/h, full force at {v} km/h on {surface}"))  # fmt: skip
    for first, second, tag in ((HIGH, LOW, "high_low"), (LOW, HIGH, "low_high")):
        for v in (50, 75):
            if tag == "high_low":
                tests.append(CatalogueTest(
                    f"jump_{tag}_{v}kmh", "dry", (*COMMON, *_jump(first, second, v)), _no_lock(JUMP_AT_S),
                    f"longest lock above 15 km/h after a jump {first} -> {second} near {v} km/h"))  # fmt: skip
            else:
                tests.append(CatalogueTest(
                    f"jump_{tag}_{v}kmh", "dry", (*COMMON, *_jump(first, second, v)), _rise,
                    f"time to 75 % of the {second} deceleration after a jump {first} -> {second} near {v} km/h "
                    "(and no lock)"))  # fmt: skip
    for surface in ("dry", "wet", "snow", "ice"):
        tests.append(CatalogueTest(
            f"stopping_distance_{surface}", surface, COMMON, _stop,
            f"stop from 25 m/s on {surface} over the limit with drag"))  # fmt: skip
    return tuple(tests)
