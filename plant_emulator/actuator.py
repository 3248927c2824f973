"""Brake actuator: the hydraulic path from torque request to torque at the wheel.

A dead time (``dead_time_s``: a request reaches the brake this much later, as valve
switching and the pressure wave in the line delay it), then a first-order lag (time
constant ``tau_s``) with a rate limit, and saturation to 0..T_max. With no dead time,
``tau_s = 0`` and no rate limit it is ideal (the paper's case): the applied torque is the
saturated request, held over the ECU period. The dead time's queue of requests in flight
lives in the plant's state (``PlantState.pending``), so this stays a pure description.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class BrakeActuator:
    """tau_s [s] lag (0: none); rate_nm_per_s [N m/s] (inf: none); T_max [N m] saturation;
    dead_time_s [s] transport delay of the request (0: none)."""

    T_max: float
    tau_s: float = 0.0
    rate_nm_per_s: float = math.inf
    dead_time_s: float = 0.0

    @property
    def ideal(self) -> bool:
        return self.tau_s == 0.0 and math.isinf(self.rate_nm_per_s) and self.dead_time_s == 0.0

    def saturate(self, torque_nm: float) -> float:
        return 0.0 if torque_nm < 0.0 else (self.T_max if torque_nm > self.T_max else torque_nm)

    def advance(self, applied_nm: float, request_nm: float, h_s: float) -> float:
        """The applied torque h later: the lag solved exactly over h (the request held),
        then the change limited to rate * h. Exact stepping keeps a fast lag stable at any
        substep, where integrating it inside the RK4 would need h << tau."""
        if self.tau_s > 0.0:
            target = request_nm + (applied_nm - request_nm) * math.exp(-h_s / self.tau_s)
        else:
            target = request_nm
        dmax = self.rate_nm_per_s * h_s
        d = target - applied_nm
        if d > dmax:
            d = dmax
        elif d < -dmax:
            d = -dmax
        return applied_nm + d
