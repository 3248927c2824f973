"""What a run with faults reports: the faults declared, the ECU's fault memory (merged over
restarts), the longest wheel lock, and how long the ECU took to modulate again."""

from __future__ import annotations

from typing import Any

import numpy as np

from scenarios.faults import Fault

LOCK_SLIP = -0.5  # a wheel this far below the car counts as locked
LOCK_MIN_SPEED_MPS = 1.5  # below this the ECU hands over to the driver anyway (passive)


def merge_fault_memory(into: dict[str, dict], more: dict[str, dict]) -> None:
    """Fold one ECU process's fault memory into the run's (an ECU restart starts empty)."""
    for name, rec in more.items():
        old = into.get(name)
        into[name] = dict(rec) if old is None else {
            "first_s": min(old["first_s"], rec["first_s"]), "last_s": max(old["last_s"], rec["last_s"]),
            "count": old["count"] + rec["count"]}  # fmt: skip


def longest_lock_s(cols: dict[str, np.ndarray], period_s: float) -> tuple[float, float | None]:
    """The longest stretch with the wheel locked while the car is faster than 1.5 m/s, and its start."""
    locked = (cols["slip"] < LOCK_SLIP) & (cols["v_mps"] > LOCK_MIN_SPEED_MPS)
    best = cur = 0
    start = best_start = None
    for i, x in enumerate(locked):
        if x:
            if cur == 0:
                start = i
            cur += 1
            if cur > best:
                best, best_start = cur, start
        else:
            cur = 0
    return best * period_s, (float(cols["t_s"][best_start]) if best_start is not None else None)


def recovery_periods(cols: dict[str, np.ndarray], after_s: float, period_s: float) -> tuple[int | None, int | None]:
    """(periods from ``after_s`` until the ECU answers again, periods from that answer until
    it modulates (ABS_ACTIVE) again: its resynchronisation)."""
    t, mode = cols["t_s"], cols["mode"]
    answered = np.flatnonzero((t >= after_s) & np.isfinite(mode))
    if not answered.size:
        return None, None
    active = np.flatnonzero((t >= t[answered[0]]) & (mode == 1))
    first = int(round((t[answered[0]] - after_s) / period_s))
    return first, (int(round((t[active[0]] - t[answered[0]]) / period_s)) if active.size else None)


def fault_summary(faults: tuple[Fault, ...], memory: dict[str, dict], cols: dict[str, np.ndarray],
                  period_s: float) -> dict[str, Any]:  # fmt: skip
    """The summary's fault section; empty without faults."""
    if not faults and not memory:
        return {}
    lock, lock_at = longest_lock_s(cols, period_s)
    per_fault = []
    for f in faults:
        entry: dict[str, Any] = {"fault": f.label(), "kind": f.kind, "start_s": f.start_s,
                                 "end_s": None if np.isinf(f.end_s) else f.end_s}  # fmt: skip
        if not np.isinf(f.end_s):
            answered, resync = recovery_periods(cols, f.end_s, period_s)
            entry["answered_again_after_periods"] = answered
            entry["resync_periods"] = resync
        per_fault.append(entry)
    return {"faults": per_fault, "fault_memory": memory, "longest_wheel_lock_s": lock, "longest_wheel_lock_at_s": lock_at}
