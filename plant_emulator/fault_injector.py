"""Fault injection in the plant node: what happens to the frames it sends.

The pure plant computes the truth; the injector then drops, delays, duplicates, reorders,
corrupts or falsifies the sensor frames of each period before they reach the bus, as a
broken harness, sensor or gateway would (see ``scenarios.faults.KINDS``). Everything is
decided by the period index and a seeded random stream, so a lockstep run with faults is
reproducible.
"""

from __future__ import annotations

from collections.abc import Callable

from typing import NamedTuple

import numpy as np

import dbc
from dbc import ERROR, CanFrame
from scenarios.faults import FRAME_KINDS, Fault


class PeriodFrames(NamedTuple):
    """What leaves the plant in one period, and whether period k's WheelSpeed went out
    intact (if not, in lockstep there is no answer to wait for)."""

    frames: list[CanFrame]
    answerable: bool


class FaultInjector:
    """Applies the frame and sensor faults active at each period to the plant's frames."""

    def __init__(self, faults: tuple[Fault, ...], period_s: float, seed: int = 0):
        self.faults = tuple(f for f in faults if f.kind in FRAME_KINDS)
        self.period_s = period_s
        self.codec = dbc.get_codec()
        self.rng = np.random.default_rng(seed + 7919)  # its own stream: faults don't shift the sensor noise
        self._held: list[tuple[int, CanFrame]] = []  # (release period, frame) for delay and reorder
        self._stuck: dict[Fault, float] = {}
        self._frozen: dict[Fault, int] = {}
        self._error_id = dbc.frame_id(dbc.WheelSpeed)  # error frames where the WheelSpeed would be

    def active(self, t_s: float) -> list[Fault]:
        return [f for f in self.faults if f.active(t_s)]

    def silent(self, t_s: float) -> bool:
        return any(f.kind == "silence" for f in self.active(t_s))

    def period(self, k: int, ref: dbc.VehicleSpeedRef, ws: dbc.WheelSpeed,
               encode: Callable[[dbc.Frame], tuple[int, bytes]] | None = None) -> PeriodFrames:  # fmt: skip
        """The frames to send in period k (ref, then wheel speed, then anything released);
        ``encode``: the node's (authenticating) encoder, by default the plain codec."""
        enc = self.codec.encode if encode is None else encode

        def _frame(frame: dbc.Frame) -> CanFrame:
            return CanFrame(*enc(frame))

        t = k * self.period_s
        active = self.active(t)
        kinds = {f.kind for f in active}
        released = [m for (due, m) in self._held if due <= k]
        self._held = [(due, m) for (due, m) in self._held if due > k]
        if "silence" in kinds:
            return PeriodFrames(released, False)
        answerable = True
        for f in active:  # signal faults: the frame stays valid (CRC and counter right)
            if f.kind == "stuck_value":
                ws = ws._replace(wheel_speed_meas=self._stuck.setdefault(f, ws.wheel_speed_meas))
            elif f.kind == "spike":
                ws = ws._replace(wheel_speed_meas=max(0.0, ws.wheel_speed_meas + f.arg))
            elif f.kind == "dropout":
                ws = ws._replace(sensor_status=dbc.SensorStatus.DROPOUT, wheel_speed_meas=0.0)
            elif f.kind == "freeze_counter":
                first = f not in self._frozen  # the first frame of the fault is still in sequence
                c = self._frozen.setdefault(f, ws.counter)
                ws, ref = ws._replace(counter=c), ref._replace(counter=c)
                answerable = answerable and first
        ref_f, ws_f = _frame(ref), _frame(ws)
        if "corrupt" in kinds:
            answerable = False
            data = bytearray(ws_f.data)
            data[4] ^= 0x01  # a bit of the wheel speed, after the CRC was computed
            ws_f = CanFrame(ws_f.arbitration_id, bytes(data))
        out = [ref_f]
        if any(f.kind == "drop" and (f.arg >= 1.0 or self.rng.random() < f.arg) for f in active):
            answerable = False
        elif "delay" in kinds:
            d = int(max(f.arg for f in active if f.kind == "delay"))
            self._held.append((k + d, ws_f))
            answerable = False
        elif "reorder" in kinds:
            self._held.append((k + 1, ws_f))  # goes out after period k+1's frame
            answerable = False
        else:
            out.append(ws_f)
            if "duplicate" in kinds:
                out.append(ws_f)
        out.extend(released)
        if "error_frames" in kinds:
            out.append(CanFrame(self._error_id, bytes(8), ERROR))
        return PeriodFrames(out, answerable)
