"""Per-run metrics of a braking trace: pure functions over the trace's columns.

A trace is the dict of numpy columns that ``abs-bench sim``, the lockstep run and the bus
run all give (``t_s``, ``v_mps``, ``omega_v_radps``, ``omega_w_radps``, ``slip``,
``slip_target``, ``mode``, ...). The definitions, with their sources, are those of the
README's "Verification catalogue" section; ``tools.verify`` builds its verdicts on these
and sweeps can reuse them.
"""

from __future__ import annotations

import math

import numpy as np

from plant_emulator.road import RoadProfile

KMH = 1.0 / 3.6  # [m/s] per km/h
LOCK_SLIP = -0.98  # a wheel turning at 2 % of the vehicle's speed or less is locked (FMVSS 135: "100 % slip")
LOCK_TOLERANCE_S = 0.1  # FMVSS 135 S7 and R13-H Annex 6: lock allowed above 15 km/h only for <= 0.1 s
LOCK_MIN_SPEED_MPS = 15.0 * KMH  # below 15 km/h a lock is allowed (R13-H Annex 6, FMVSS 135)


def stopped(trace: dict[str, np.ndarray], stop_speed_mps: float) -> bool:
    """The car came below ``stop_speed_mps``: a run's last row is the period at whose end
    the speed fell below it, so its speed lies within one period's decrement of it."""
    v = trace["v_mps"]
    if len(v) < 2:
        return False
    step = max(0.0, float(v[-2] - v[-1]))
    return bool(v[-1] < stop_speed_mps + 1.5 * step + 1e-9)


def stop_distance_m(trace: dict[str, np.ndarray]) -> float:
    """The distance travelled over the run [m]."""
    return float(trace["distance_m"][-1])


def _piece_in_time(v: float, a: float, c: float, dt: float) -> tuple[float, float]:
    """(speed, distance) after dt [s] of M dv/dt = -(M a + C_v v^2), a = mu g, c = C_v / M_v;
    speed 0 and the distance to rest when the car stops within dt (dt may be inf)."""
    if a <= 0.0:  # no adhesion: drag alone, dv/dt = -c v^2, never at rest in finite time
        if c <= 0.0:
            return v, v * dt
        return v / (1.0 + c * v * dt), math.log1p(c * v * dt) / c
    if c <= 0.0:
        v1 = v - a * dt
        return (0.0, v * v / (2.0 * a)) if v1 <= 0.0 else (v1, (v * v - v1 * v1) / (2.0 * a))
    # v(t) = sqrt(a/c) tan(atan(v sqrt(c/a)) - sqrt(a c) t); distance ln((a + c v^2) / (a + c v1^2)) / (2 c)
    th = math.atan(v * math.sqrt(c / a)) - math.sqrt(a * c) * dt
    v1 = math.sqrt(a / c) * math.tan(th) if th > 0.0 else 0.0
    return v1, math.log((a + c * v * v) / (a + c * v1 * v1)) / (2.0 * c)


def _piece_in_distance(v: float, a: float, c: float, dx: float) -> tuple[float, float]:
    """(speed, distance) after dx [m] of the same motion (v dv/dx = -(a + c v^2)); speed 0 and
    the distance to rest when the car stops within dx (dx may be inf)."""
    if a <= 0.0:  # drag alone: dv/dx = -c v
        return (v * math.exp(-c * dx) if c > 0.0 else v), dx
    rest = v * v / (2.0 * a) if c <= 0.0 else math.log1p(c * v * v / a) / (2.0 * c)
    if rest <= dx:
        return 0.0, rest
    v1_sq = v * v - 2.0 * a * dx if c <= 0.0 else (v * v + a / c) * math.exp(-2.0 * c * dx) - a / c
    return math.sqrt(max(v1_sq, 0.0)), dx


def limit_on_road_m(v0_mps: float, road: RoadProfile, g: float, drag_per_mass: float) -> float:
    """The shortest stop from v0 with wind drag (c = C_v / M_v [1/m]) on a road whose peak
    adhesion changes with time or distance (``RoadProfile``): the car at each instant
    braking at the peak of the road under it, M dv/dt = -(mu(t or x) M g + C_v v^2), solved
    in closed form piece by piece between the profile's edges; on a uniform road
    ln(1 + c v0^2 / (mu g)) / (2 c), v0^2 / (2 mu g) without drag. A road whose last piece
    has no adhesion gives inf. Written by hand: it is the two closed forms above between
    the edges; an ODE solver would only approximate them."""
    edges = sorted({e for seg in road.segments for e in (seg.start, seg.end) if 0.0 < e < math.inf})
    piece = _piece_in_time if road.by == "time" else _piece_in_distance
    v, x, lo = v0_mps, 0.0, 0.0
    for hi in [*edges, math.inf]:
        v, dx = piece(v, road.peak_at(lo, lo) * g, drag_per_mass, hi - lo)  # lo: a time or a distance
        x += dx
        if v <= 0.0:
            return x
        lo = hi
    return math.inf


def stop_ratio(trace: dict[str, np.ndarray], limit_m: float) -> float:
    """Stop distance over the physical limit (1.0: the limit; below 1 cannot happen with drag)."""
    return stop_distance_m(trace) / limit_m


def max_lock_s(trace: dict[str, np.ndarray], min_speed_mps: float = LOCK_MIN_SPEED_MPS,
               lock_slip: float = LOCK_SLIP, after_s: float = 0.0) -> float:  # fmt: skip
    """The longest stretch [s] during which the wheel is locked (true slip <= ``lock_slip``)
    while the car is faster than ``min_speed_mps``, from ``after_s`` on."""
    t, v, lam = trace["t_s"], trace["v_mps"], trace["slip"]
    if len(t) < 2:
        return 0.0
    dt = float(t[1] - t[0])
    locked = (lam <= lock_slip) & (v > min_speed_mps) & (t >= after_s)
    longest = run = 0
    for x in locked:
        run = run + 1 if x else 0
        longest = max(longest, run)
    return longest * dt


def slip_rms(trace: dict[str, np.ndarray], min_speed_mps: float = 1.0) -> float:
    """RMS of the true slip's error against the ECU's target while ABS is active (mode 1)
    and the car is above ``min_speed_mps`` (NaN: never active)."""
    sel = (trace["mode"] == 1) & (trace["v_mps"] > min_speed_mps)
    if not np.any(sel):
        return float("nan")
    e = trace["slip"][sel] - trace["slip_target"][sel]
    return float(np.sqrt(np.mean(e * e)))


def crossing_time_s(trace: dict[str, np.ndarray], speed_mps: float) -> float:
    """When the true speed first falls to ``speed_mps`` [s], interpolated (NaN: never)."""
    t, v = trace["t_s"], trace["v_mps"]
    idx = np.flatnonzero(v <= speed_mps)
    if not len(idx):
        return float("nan")
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    f = (v[i - 1] - speed_mps) / (v[i - 1] - v[i])
    return float(t[i - 1] + f * (t[i] - t[i - 1]))


def braking_rate_z(trace: dict[str, np.ndarray], g: float, v_from_mps: float = 45.0 * KMH,
                   v_to_mps: float = 15.0 * KMH) -> float:  # fmt: skip
    """z_AL of R13-H Annex 6: the mean braking rate (deceleration over g) from the time
    t_m the car takes to slow from 45 to 15 km/h, z = (v_from - v_to) / (g t_m) = 0.849 / t_m."""
    t1, t2 = crossing_time_s(trace, v_from_mps), crossing_time_s(trace, v_to_mps)
    if not (t2 > t1):
        return float("nan")
    return (v_from_mps - v_to_mps) / (g * (t2 - t1))


def road_peak_over(trace: dict[str, np.ndarray], road: RoadProfile, v_from_mps: float = 45.0 * KMH,
                   v_to_mps: float = 15.0 * KMH) -> float:  # fmt: skip
    """k_M for ``adhesion_utilisation``: the road's peak under the car while it slows from
    v_from to v_to (the rows between the two crossings), NaN where it changes there or
    the car never slows through both."""
    t1, t2 = crossing_time_s(trace, v_from_mps), crossing_time_s(trace, v_to_mps)
    if not (t2 > t1):
        return float("nan")
    t, x = trace["t_s"], trace["distance_m"]
    i1 = max(0, int(np.searchsorted(t, t1)) - 1)  # the rows from the one before the first crossing
    i2 = min(len(t) - 1, int(np.searchsorted(t, t2)))  # to the one at or after the second
    peaks = {road.peak_at(float(t[i]), float(x[i])) for i in range(i1, i2 + 1)}
    return peaks.pop() if len(peaks) == 1 else float("nan")


def adhesion_utilisation(trace: dict[str, np.ndarray], g: float, k_M: float) -> float:
    """epsilon = z_AL / k_M (R13-H Annex 6, 1.1): the braking rate with ABS over k_M, the
    peak braking rate the road allows (its peak adhesion)."""
    return braking_rate_z(trace, g) / k_M


def decel_rise_time_s(trace: dict[str, np.ndarray], after_s: float, level_mps2: float, window_s: float = 0.05) -> float:
    """After ``after_s``, the time [s] until the vehicle's deceleration, averaged over
    ``window_s``, first reaches ``level_mps2`` (NaN: never before the car is below 15 km/h)."""
    t, v = trace["t_s"], trace["v_mps"]
    if len(t) < 3:
        return float("nan")
    dt = float(t[1] - t[0])
    n = max(1, int(round(window_s / dt)))
    i0 = int(np.searchsorted(t, after_s))
    for i in range(i0 + n, len(t)):
        if v[i] < LOCK_MIN_SPEED_MPS:
            break
        if (v[i - n] - v[i]) / (t[i] - t[i - n]) >= level_mps2:
            return float(t[i] - after_s)
    return float("nan")
