"""Test helper: the TRUE one-wheel plant and open-/closed-loop runs for the observers.

This is the test's stand-in for the plant emulator, kept out of ``ecu/`` on purpose: the
ECU must never contain the true plant. Same equations as the ECU's model (eqs. 7-8), but
with the road's adhesion peak ``mu_p`` (0.8 in the paper) instead of the model's (0.7),
integrated with fine RK4 substeps, a wheel that cannot turn backwards under a brake, and
a wheel-speed sensor with noise, quantisation and an optional tone-wheel staircase.

The brake torque comes from a simple slip loop, not the paper's sliding controller:
feedback linearisation of eq. (11), ``dlambda/dt = -k_slip (lambda - lambda_d)``, on the
true states (``feedback="truth"``: the observer runs open-loop, beside the loop) or on the
observer's estimate with the ECU's nominal curve (``feedback="estimate"``: Fig. 7's setting,
where the controller believes what the observer tells it).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ecu.model import NominalModel, slip
from ecu.observer import Estimate, Observer

G = 9.81


@dataclass(frozen=True)
class Car:
    """One wheel of a passenger car: the brief's numbers (C_v = 0 as in the paper)."""

    M_v: float = 1500.0  # vehicle mass [kg]
    N_w: int = 4  # wheels sharing the braking
    J_w: float = 1.0  # wheel inertia [kg m^2]
    r_w: float = 0.3  # wheel radius [m]

    @property
    def N_v(self) -> float:
        """Normal force on one wheel, equal load [N]."""
        return self.M_v * G / self.N_w

    @property
    def b1N(self) -> float:
        return self.N_w * self.N_v / (self.M_v * self.r_w)

    @property
    def b2N(self) -> float:
        return self.r_w * self.N_v / self.J_w

    @property
    def b3(self) -> float:
        return 1.0 / self.J_w

    def model(self, mu_p: float, lambda_p: float) -> NominalModel:
        """The ECU's nominal model for this car with the given adhesion peak."""
        return NominalModel(b1N=self.b1N, b2N=self.b2N, b3=self.b3, a1=0.0, mu_p=mu_p, lambda_p=lambda_p)


@dataclass(frozen=True)
class Sensor:
    """Wheel-speed sensor: Gaussian noise [rad/s], quantisation step [rad/s], tone wheel.

    With ``teeth`` > 0 the reading is a period measurement: 2 pi / teeth divided by the
    time between the last two tooth edges (timer resolution ``timer_s``), held until the
    next edge but bounded by 2 pi / teeth over the time since the last edge -- a staircase
    that lags by half a tooth period and updates less often as the wheel slows down.
    """

    sigma: float = 0.0
    quantum: float = 0.0
    teeth: int = 0
    timer_s: float = 1e-6
    seed: int = 1


@dataclass
class Run:
    """Arrays along a run, one entry per ECU period (after the step)."""

    t: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    u: np.ndarray
    y: np.ndarray
    x1_hat: np.ndarray
    x2_hat: np.ndarray
    states: list[Any] = field(default_factory=list)

    def rel_speed_error(self) -> np.ndarray:
        """(v_est - v) / v = (x1_hat - x1) / x1."""
        return (self.x1_hat - self.x1) / self.x1


def true_derivatives(car: Car, mu_p: float, lambda_p: float, x1: float, x2: float, u: float) -> tuple[float, float]:
    """eq. (7) with the road's curve; the plant's truth."""
    lam = slip(x1, x2)
    mu = 2.0 * mu_p * lambda_p * lam / (lambda_p * lambda_p + lam * lam)
    return car.b1N * mu, -car.b2N * mu + car.b3 * u


def slip_loop_torque(
    car: Car, curve: NominalModel, x1: float, x2: float, lambda_d: float, k_slip: float, torque_max: float
) -> float:
    """Feedback linearisation of eq. (11) on (x1, x2) with ``curve``'s mu: u in [-torque_max, 0]."""
    lam = slip(x1, x2)
    mu = curve.mu(lam)
    u = ((car.b2N + (1.0 + lam) * car.b1N) * mu - k_slip * x1 * (lam - lambda_d)) / car.b3
    return min(0.0, max(-torque_max, u))


def run(
    observer: Observer[Any],
    *,
    car: Car = Car(),
    road_mu_p: float | Callable[[float], float] = 0.8,
    lambda_p: float = 0.2,
    slip_schedule: Callable[[float], float] = lambda t: -0.12,
    torque: Callable[[float], float] | None = None,
    feedback: str = "truth",
    ecu_curve: NominalModel | None = None,
    v0: float = 25.0,
    slip0: float = -0.02,
    x1_hat0_factor: float = 1.0,
    period_s: float = 1e-3,
    substeps: int = 10,
    duration_s: float = 2.0,
    stop_speed_mps: float = 0.5,
    k_slip: float = 30.0,
    torque_max: float = 1500.0,
    sensor: Sensor = Sensor(),
    keep_states: bool = False,
) -> Run:
    """Integrate the truth and run ``observer`` once per ECU period.

    Over each period the torque is held (zero-order hold), the truth is integrated with
    ``substeps`` RK4 steps, then the sensor is read and the observer steps with the torque
    that was applied over the period. ``torque(t)`` overrides the slip loop. The run ends
    at ``duration_s`` or when the vehicle is slower than ``stop_speed_mps``.
    """
    rng = random.Random(sensor.seed)
    x1 = v0 / car.r_w
    x2 = (1.0 + slip0) * x1
    y = x2
    st = observer.initial(y, x1_hat0_factor * x1)
    est = Estimate(x1_hat0_factor * x1, y)
    h = period_s / substeps
    road = road_mu_p if callable(road_mu_p) else (lambda t, c=road_mu_p: c)
    tooth = 2.0 * math.pi / sensor.teeth if sensor.teeth else 0.0
    angle = 0.0
    t_last_edge = 0.0
    t_prev_edge = -tooth / max(x2, 1e-9)  # as if the wheel had been turning at x2
    y_tooth = x2
    rows: list[tuple[float, ...]] = []
    states: list[Any] = []
    t = 0.0
    n = int(round(duration_s / period_s))
    for _k in range(n):
        mu_p = road(t)
        if torque is not None:
            u = torque(t)
        elif feedback == "truth":
            u = slip_loop_torque(car, car.model(mu_p, lambda_p), x1, x2, slip_schedule(t), k_slip, torque_max)
        else:
            curve = ecu_curve if ecu_curve is not None else car.model(0.7, lambda_p)
            u = slip_loop_torque(car, curve, est.x1, est.x2, slip_schedule(t), k_slip, torque_max)
        for i in range(substeps):
            a1, a2 = true_derivatives(car, mu_p, lambda_p, x1, x2, u)
            b1, b2 = true_derivatives(car, mu_p, lambda_p, x1 + 0.5 * h * a1, x2 + 0.5 * h * a2, u)
            c1, c2 = true_derivatives(car, mu_p, lambda_p, x1 + 0.5 * h * b1, x2 + 0.5 * h * b2, u)
            d1, d2 = true_derivatives(car, mu_p, lambda_p, x1 + h * c1, x2 + h * c2, u)
            x2_old = x2
            x1 += h * (a1 + 2.0 * b1 + 2.0 * c1 + d1) / 6.0
            x2 += h * (a2 + 2.0 * b2 + 2.0 * c2 + d2) / 6.0
            x2 = max(x2, 0.0)  # a brake holds the wheel; it does not turn it backwards
            x1 = max(x1, 0.0)
            if tooth:
                a_new = angle + 0.5 * h * (x2_old + x2)
                if math.floor(a_new / tooth) > math.floor(angle / tooth):
                    edge_angle = math.floor(a_new / tooth) * tooth
                    frac = (edge_angle - angle) / (a_new - angle)
                    te = t + i * h + frac * h
                    te = round(te / sensor.timer_s) * sensor.timer_s
                    t_prev_edge, t_last_edge = t_last_edge, te
                    if t_last_edge > t_prev_edge:
                        y_tooth = tooth / (t_last_edge - t_prev_edge)
                angle = a_new
        t += period_s
        # Held between edges, but no faster than one pitch over the time since the last edge.
        y = min(y_tooth, tooth / (t - t_last_edge)) if tooth and t > t_last_edge else (y_tooth if tooth else x2)
        if sensor.sigma:
            y += rng.gauss(0.0, sensor.sigma)
        if sensor.quantum:
            y = round(y / sensor.quantum) * sensor.quantum
        st, est = observer.step(st, y, u)
        if keep_states:
            states.append(st)
        rows.append((t, x1, x2, u, y, est.x1, est.x2))
        if x1 * car.r_w < stop_speed_mps:
            break
    a = np.array(rows)
    return Run(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], a[:, 6], states)


def fig8_schedule(t: float) -> float:
    """Desired slip of the paper's Fig. 8: -0.2, then -0.1 after 1 s."""
    return -0.2 if t < 1.0 else -0.1
