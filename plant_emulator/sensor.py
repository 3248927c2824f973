"""Wheel-speed sensor: a tone wheel read by edge timing, as an ABS ECU reads it.

With ``teeth = 0`` the sensor is ideal (the paper's case): it reports the true wheel
speed at the sample instant, plus noise if ``noise_std_radps > 0``.

With a tone wheel of N teeth, an edge passes every 2 pi / N of wheel angle. At 1 ms
periods fewer than one edge arrives per period at road speeds (48 teeth at 80 rad/s
give an edge every 1.6 ms), so counting edges per period is useless; an ABS timestamps
edges with a fast timer and divides angle by time. Each period this sensor reports
n * (2 pi / N) / (t_last - t_ref): the n edges seen since the last edge of the previous
report, over the time between them, with edge times quantised to the timer's
resolution. With no new edge the value is held, but bounded by (2 pi / N) / (t - t_last)
(the wheel cannot be faster than that, or an edge would have come). Below
``min_detect_radps`` a passive sensor's signal is too weak to trigger; no edge for
``dropout_timeout_s`` gives status DROPOUT and speed 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple


class SensorStatus(IntEnum):
    OK = 0
    DROPOUT = 1


@dataclass(frozen=True, slots=True)
class WheelSpeedSensor:
    """teeth: tone-wheel teeth (0: ideal sensor); timer_resolution_s: edge timestamp step;
    noise_std_radps: additive Gaussian noise; min_detect_radps: no edges below this speed;
    dropout_timeout_s: no edge for this long means drop-out."""

    teeth: int = 0
    timer_resolution_s: float = 1e-6
    noise_std_radps: float = 0.0
    min_detect_radps: float = 0.0
    dropout_timeout_s: float = 0.05

    @property
    def pitch_rad(self) -> float:
        return 2.0 * math.pi / self.teeth if self.teeth else 0.0


class SensorState(NamedTuple):
    """Edge bookkeeping: angle since the last edge, the last edge time, the reference
    edge of the last report, edges since that report, and the last reported value."""

    angle_rad: float = 0.0
    last_edge_s: float = -math.inf
    ref_edge_s: float = -math.inf
    new_edges: int = 0
    held_radps: float = 0.0


class SensorReading:
    __slots__ = ("omega_radps", "status")

    omega_radps: float
    status: SensorStatus

    def __init__(self, omega_radps: float, status: SensorStatus) -> None:
        self.omega_radps = omega_radps
        self.status = status


def start_state(sensor: WheelSpeedSensor, omega_w: float) -> SensorState:
    """A sensor that has been turning at omega_w: one edge just passed, another a pitch earlier."""
    if not sensor.teeth or omega_w <= 0.0:
        return SensorState(held_radps=omega_w)
    period = sensor.pitch_rad / omega_w
    return SensorState(0.0, 0.0, -period, 1, omega_w)


def track_edges(sensor: WheelSpeedSensor, st: SensorState, t0: float, h: float, w0: float, w1: float) -> SensorState:
    """Advance the tone wheel over one substep [t0, t0 + h] with the wheel speed going
    linearly from w0 to w1; register each edge with its interpolated, quantised time."""
    if not sensor.teeth:
        return st
    pitch = sensor.pitch_rad
    dtheta = 0.5 * (w0 + w1) * h
    angle = st.angle_rad + dtheta
    if angle < pitch:
        return SensorState(angle, st.last_edge_s, st.ref_edge_s, st.new_edges, st.held_radps)  # not _replace: per substep
    last, new = st.last_edge_s, st.new_edges
    detect = 0.5 * (w0 + w1) >= sensor.min_detect_radps
    res = sensor.timer_resolution_s
    while angle >= pitch:
        angle -= pitch
        if detect:
            # Time at which the edge passed, assuming constant speed over the substep.
            frac = 1.0 - angle / dtheta if dtheta > 0 else 1.0
            t_edge = round((t0 + frac * h) / res) * res
            last = t_edge
            new += 1
    return SensorState(angle, last, st.ref_edge_s, new, st.held_radps)


def read(sensor: WheelSpeedSensor, st: SensorState, t: float, omega_true: float, noise: float) -> tuple[SensorState, SensorReading]:
    """The report at time t; ``noise`` is a standard-normal sample supplied by the caller
    (the core stays pure: the random stream lives in the I/O shell)."""
    if not sensor.teeth:
        return st, SensorReading(max(0.0, omega_true + sensor.noise_std_radps * noise), SensorStatus.OK)
    if t - st.last_edge_s > sensor.dropout_timeout_s:
        return st._replace(ref_edge_s=st.last_edge_s, new_edges=0, held_radps=0.0), SensorReading(0.0, SensorStatus.DROPOUT)
    held = st.held_radps
    ref = st.ref_edge_s
    if st.new_edges > 0 and st.last_edge_s > ref:
        held = st.new_edges * sensor.pitch_rad / (st.last_edge_s - ref)
        ref = st.last_edge_s
    since = t - st.last_edge_s
    if since > 0.0:
        held = min(held, sensor.pitch_rad / since)
    value = max(0.0, held + sensor.noise_std_radps * noise)
    return SensorState(st.angle_rad, st.last_edge_s, ref, 0, held), SensorReading(value, SensorStatus.OK)
