"""Figures of merit of one stop, from its trace: what ``summary.json`` holds."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from plant_emulator.road import RoadProfile
from tools.analysis.metrics import limit_on_road_m

TRACKING_MIN_SPEED_MPS = 1.0  # slip tracking is judged down to this speed (the paper's Fig. 5 claim)
SETTLE_TOLERANCE = 0.005  # a target counts as settled once |slip - target| <= this


def target_segments(t: np.ndarray, target: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [i0, i1) over which the slip target is constant."""
    edges = [0, *(np.flatnonzero(np.diff(target) != 0) + 1).tolist(), len(t)]
    return [(a, b) for a, b in zip(edges, edges[1:]) if b > a]


def reaching(t: np.ndarray, s: np.ndarray, phi: float, i0: int, i1: int) -> int | None:
    """First index in [i0, i1) where |s| <= phi: the boundary layer is reached (eq. 22)."""
    hit = np.flatnonzero(np.abs(s[i0:i1]) <= phi)
    return int(i0 + hit[0]) if hit.size else None


def summarise(cols: dict[str, np.ndarray], *, period_s: float, phi: float, road: RoadProfile, g: float,
              T_max: float, stopped: bool, drag_per_mass: float = 0.0) -> dict[str, Any]:  # fmt: skip
    """Stop time and distance, deceleration, slip tracking, reaching, saturation, and the
    physical limit on the road's profile, v0^2 / (2 mu_p g) on a uniform one, with the
    ratio to it."""
    t, v = cols["t_s"], cols["v_mps"]
    slip, target, s = cols["slip"], cols["slip_target"], cols["s"]
    end_t = float(t[-1] + period_s)
    end_dist = float(cols["distance_m"][-1] + v[-1] * period_s)
    v0 = float(v[0])
    i1 = int(round(1.0 / period_s))
    decel = (v0 - float(v[i1])) / 1.0 / g if len(v) > i1 else None

    reaches = []
    tracked = np.zeros(len(t), dtype=bool)
    err_all = np.abs(slip - target)
    for a, b in target_segments(t, target):
        r = reaching(t, s, phi, a, b)
        settled = reaching(t, err_all, SETTLE_TOLERANCE, a, b)
        reaches.append({
            "target": float(target[a]),
            "from_s": float(t[a]),
            "reached_s": None if r is None else float(t[r] - t[a]),
            "settled_s": None if settled is None else float(t[settled] - t[a]),
        })  # fmt: skip
        if settled is not None:
            tracked[settled:b] = True
    tracked &= v >= TRACKING_MIN_SPEED_MPS
    err = np.abs(slip - target)[tracked]
    # With drag c = C_v / M_v on a uniform road: ln(1 + c v0^2 / (mu g)) / (2 c); piece by
    # piece where the road's peak changes (an icy patch, an adhesion jump).
    limit = limit_on_road_m(v0, road, g, 0.0)
    limit_drag = limit_on_road_m(v0, road, g, drag_per_mass)
    active = cols["mode"] == 1 if "mode" in cols else np.ones(len(t), dtype=bool)
    sat = (cols["brake_torque_cmd_nm"] >= T_max - 1e-9) & active  # the controller asked for all there is
    return {
        "stopped": stopped,
        "stop_time_s": end_t if stopped else None,
        "stop_distance_m": end_dist if stopped else None,
        "end_time_s": end_t,
        "distance_m": end_dist,
        "v0_mps": v0,
        "v_end_mps": float(v[-1]),
        "mean_decel_first_second_g": decel,
        "reaching_time_s": reaches[0]["reached_s"] if reaches else None,
        "settling_time_s": reaches[0]["settled_s"] if reaches else None,
        "reaching": reaches,
        "slip_error_rms": float(np.sqrt(np.mean(err**2))) if err.size else None,
        "slip_error_max": float(err.max()) if err.size else None,
        "slip_error_note": f"true |slip - target| once each target is settled (within {SETTLE_TOLERANCE}), while v >= {TRACKING_MIN_SPEED_MPS} m/s; reached_s: |s| <= phi (the boundary layer, eq. 22)",
        "time_at_torque_limit_s": float(sat.sum() * period_s),
        "time_abs_active_s": float(active.sum() * period_s),
        "time_handed_to_driver_s": float((~active).sum() * period_s),  # passive below the ECU's minimum speed
        "physical_limit_stop_distance_m": limit,
        "stop_distance_ratio": (end_dist / limit) if stopped and limit > 0 else None,
        "physical_limit_with_drag_m": limit_drag,
        "stop_distance_ratio_with_drag": (end_dist / limit_drag) if stopped else None,
        "mu_p_road": road.mu_peak,
    }


def clean(obj: Any) -> Any:
    """JSON-safe: NaN and inf become None."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [clean(v) for v in obj]
    return obj
