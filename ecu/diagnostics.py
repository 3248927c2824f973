"""ECU diagnostics: fault memory (DTC-like records) and the wheel-speed plausibility checks.

Pure bookkeeping on what the node sees, no I/O and no clock: times are the frames'
sequence times. The table of detections and reactions is in the README ("Faults").
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Callable


class Plausible(enum.Enum):
    """The verdict on one wheel-speed sample."""

    OK = 0
    SPIKE = 1  # beyond what the wheel can do since the last sample: not used, the observer predicts
    FAULT = 2  # ``confirm`` spikes in a row: the sensor itself is wrong
    STUCK = 3  # unchanged for too long while the braked wheel turns


_OK, _SPIKE, _FAULT, _STUCK = Plausible.OK, Plausible.SPIKE, Plausible.FAULT, Plausible.STUCK  # no Enum lookup per frame


@dataclass
class DtcRecord:
    """One fault-memory entry: when it was first and last seen, and how often."""

    first_s: float
    last_s: float
    count: int = 1


@dataclass
class FaultMemory:
    """DTC-like records by fault name, kept for the whole run (summary.json's fault_memory)."""

    records: dict[str, DtcRecord] = field(default_factory=dict)
    on_new: Callable[["FaultMemory"], None] | None = None  # persist: a new entry survives a crash

    def report(self, name: str, t_s: float, n: int = 1) -> None:
        rec = self.records.get(name)
        if rec is None:
            self.records[name] = DtcRecord(t_s, t_s, n)
            if self.on_new is not None:
                self.on_new(self)
        else:
            rec.last_s = t_s
            rec.count += n

    def as_dict(self) -> dict[str, dict[str, Any]]:
        return {k: {"first_s": v.first_s, "last_s": v.last_s, "count": v.count} for k, v in sorted(self.records.items())}


@dataclass
class Plausibility:
    """Checks of a wheel-speed sample against the last accepted one.

    A wheel cannot change speed faster than a_max = (T_max + r_w N_v mu_max) / J_w: a step
    beyond a_max T per elapsed period plus ``margin_radps`` is a spike and the sample is
    not used (the observer predicts instead). ``confirm`` implausible samples in a row mean
    the sensor itself is wrong (SENSOR_FAULT). A value that does not change at all for
    ``stuck_periods`` while the wheel turns faster than ``stuck_min_radps`` and the brake
    works on it is stuck: a braked wheel's speed changes by more than the signal's
    resolution every period.
    """

    a_max_radps2: float
    period_s: float
    margin_radps: float = 1.0
    confirm: int = 3
    stuck_periods: int = 20
    stuck_min_radps: float = 10.0  # a 48-tooth wheel gives an edge at least every 13 ms above this
    _last: float | None = None
    _implausible: int = 0
    _same: int = 0

    def reset(self) -> None:
        self._last, self._implausible, self._same = None, 0, 0

    def check(self, y: float, periods: int, braking: bool) -> Plausible:
        """The verdict on sample ``y`` [rad/s], ``periods`` after the last accepted one."""
        last = self._last
        if last is None:
            self._last = y
            return _OK
        if abs(y - last) > self.a_max_radps2 * self.period_s * periods + self.margin_radps:
            self._implausible += 1
            return _FAULT if self._implausible >= self.confirm else _SPIKE
        self._implausible = 0
        self._same = self._same + 1 if (y == last and braking and y > self.stuck_min_radps) else 0
        self._last = y
        return _STUCK if self._same >= self.stuck_periods else _OK
