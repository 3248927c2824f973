"""The ECU's supervisor: when the measurements can be trusted, and what to do when not.

Pure bookkeeping, no I/O and no clock: times are the frames' sequence times t_k, and
the node tells it what happened (a wheel-speed frame, a rejected frame, a timeout, a
late period). It owns the fault flags the ECU sends, its fault memory, the plausibility
checks and the fallback with its debounced recovery (the README's fault table):

* No usable WheelSpeed for ``timeout_periods`` (from the wall clock in real time, from
  the sequence gap in lockstep), a sensor drop-out, a stuck or confirmed implausible
  signal: FALLBACK. The ECU stops modulating and passes the driver's demand
  (conventional braking), as a production ABS does when it cannot trust its inputs.
* ``recovery_periods`` good samples in a row end it (RECOVERED): the node then starts its
  observer and controller afresh from the current measurement.
* A single implausible sample (a spike) is not used: the observer predicts instead.
"""

from __future__ import annotations

import enum
from typing import Final

import dbc

from .diagnostics import FaultMemory, Plausibility, Plausible

_OK: Final = Plausible.OK
_SPIKE: Final = Plausible.SPIKE
_FAULT: Final = Plausible.FAULT
_STUCK: Final = Plausible.STUCK


class Verdict(enum.Enum):
    """What the node does with one WheelSpeed sample."""

    USE = 0  # observe it and control (in fallback: pass the driver's demand meanwhile)
    PREDICT = 1  # implausible: the observer predicts and the sample is not used
    RECOVERED = 2  # fallback is over: start the observer and controller afresh from it


_USE: Final = Verdict.USE
_PREDICT: Final = Verdict.PREDICT
_RECOVERED: Final = Verdict.RECOVERED

# The fault flag a rejected frame raises (BrakeCmd.EcuFaultFlags, EcuStatus.FaultFlags).
_REASON_FLAG: Final = {
    dbc.Rejection.BAD_CRC: dbc.FaultFlag.BAD_CRC,
    dbc.Rejection.REPEATED_COUNTER: dbc.FaultFlag.BAD_COUNTER,
    dbc.Rejection.SKIPPED_COUNTER: dbc.FaultFlag.BAD_COUNTER,
    dbc.Rejection.WRONG_DLC: dbc.FaultFlag.BAD_DLC,
}


class Supervisor:
    """Fallback, plausibility, sequence gaps, timeouts and recovery of one ECU."""

    def __init__(self, *, a_max_radps2: float, period_s: float, timeout_periods: int, recovery_periods: int) -> None:
        self.timeout_periods = timeout_periods
        self.recovery_periods = recovery_periods
        self.plausibility = Plausibility(a_max_radps2, period_s)
        self.memory = FaultMemory()
        self.fault_flags = dbc.FaultFlag.NONE
        self.fallback = False
        self.good_in_row = 0
        self.timeouts = 0  # WheelSpeed timeouts (EcuDiag.WheelSpeedTimeouts)
        self.late_periods = 0  # real-time periods answered after their deadline (EcuDiag.LatePeriods)
        self.error_frames = 0

    def _enter_fallback(self, dtc: str, flag: dbc.FaultFlag, t_s: float) -> None:
        if not self.fallback:
            self.memory.report(dtc, t_s)
        self.fault_flags |= flag
        self.fallback = True
        self.good_in_row = 0

    def wheel_speed(self, t_s: float, gap: int, y: float, sensor_ok: bool, braking: bool,
                    locked: bool = False) -> Verdict:  # fmt: skip
        """One WheelSpeed sample ``y`` [rad/s] at t_k, ``gap`` periods after the last one
        that came (0: the next in sequence), with the brake applied or not; ``locked``: a
        sample without tooth edges reads as a locked wheel (``EcuCore.reads_dark_as_locked``),
        not as a drop-out."""
        if gap > 0:
            self.memory.report("LOST_FRAMES", t_s, gap)
            if gap >= self.timeout_periods and not self.fallback:
                self.timeouts += 1  # seen in the sequence (lockstep has no wall clock)
                self._enter_fallback("WHEEL_SPEED_TIMEOUT", dbc.FaultFlag.WHEEL_SPEED_TIMEOUT, t_s)
        if not sensor_ok:
            if not locked:
                self._enter_fallback("SENSOR_DROPOUT", dbc.FaultFlag.SENSOR_DROPOUT, t_s)
            self.plausibility.reset()
            return _USE  # the core sees sensor_ok False: a locked wheel, or it passes the driver's demand
        verdict = self.plausibility.check(y, 1 + gap, braking)
        if verdict is _SPIKE:
            self.memory.report("SENSOR_IMPLAUSIBLE", t_s)
            return _PREDICT
        if verdict is _STUCK:  # stays stuck until the value moves: no good samples meanwhile
            self._enter_fallback("SENSOR_STUCK", dbc.FaultFlag.SENSOR_FAULT, t_s)
            return _PREDICT
        if verdict is _FAULT:  # confirmed implausible: the new level becomes the reference
            self._enter_fallback("SENSOR_IMPLAUSIBLE", dbc.FaultFlag.SENSOR_FAULT, t_s)
            self.plausibility.reset()
            return _PREDICT
        if self.fallback:
            self.good_in_row += 1
            if self.good_in_row >= self.recovery_periods:  # debounced: the frames are back
                self.fallback = False
                self.fault_flags = dbc.FaultFlag.NONE
                return _RECOVERED
        return _USE

    def timeout(self, t_s: float) -> bool:
        """No usable WheelSpeed within the timeout (wall clock); True when this starts a fallback."""
        if self.fallback:
            return False
        self.timeouts += 1
        self._enter_fallback("WHEEL_SPEED_TIMEOUT", dbc.FaultFlag.WHEEL_SPEED_TIMEOUT, t_s)
        return True

    def rejected(self, reason: dbc.Rejection, t_s: float) -> None:
        """A frame the bus contract refused (CRC, counter, DLC, range, unknown ID)."""
        self.fault_flags |= _REASON_FLAG.get(reason, dbc.FaultFlag.NONE)
        self.memory.report(reason.name, t_s)

    def error_frame(self, t_s: float) -> None:
        self.error_frames += 1
        self.memory.report("ERROR_FRAME", t_s)

    def late(self, t_s: float) -> None:
        """A real-time period whose answer went out after its deadline."""
        self.late_periods += 1
        self.fault_flags |= dbc.FaultFlag.DEADLINE_MISS
        self.memory.report("DEADLINE_MISS", t_s)

    def reset(self) -> None:
        """BenchControl RESET: a new stop, nothing carried over but the fault memory and counts."""
        self.fallback = False
        self.good_in_row = 0
        self.plausibility.reset()
