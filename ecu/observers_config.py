"""The observers' part of ``[observer]``: the EKF's noise model and the sliding observer's gains.

Both run on the ECU's nominal model with the vehicle's data-sheet values (b1N, b2N, b3,
C_v from ``[vehicle]``), not the controller's App. A geometric means: those are a robust
design's centre, 4 % below the data sheet for +-28 % bounds, and an observer that trusts
them reads 4 % less braking force. The model's adhesion peak is the calibration value
(``mu_p_model``, default the controller's nominal 0.7).
"""

from __future__ import annotations

from scenarios.common import VehicleData
from scenarios.reader import Section

from .ekf import EkfParams, ExtendedKalmanFilter
from .lag_bank import LagBank, LagBankParams
from .model import NominalModel
from .observer import Observer
from .reference_speed import ReferenceSpeed, ReferenceSpeedParams
from .sliding_controller import SlidingControllerParams
from .sliding_observer import SlidingObserver, SlidingObserverParams


def nominal_model(veh: VehicleData, mu_p: float, lambda_p: float) -> NominalModel:
    return NominalModel(b1N=veh.b1N, b2N=veh.b2N, b3=veh.b3, a1=veh.f1_coeff, mu_p=mu_p, lambda_p=lambda_p)


REFERENCES = ("anchored", "model")
# The lag bank runs all its candidates each period of its window: a bound on that cost.
MAX_LAG_STEPS = 25


def reference(o: Section, kind: str, controller: str) -> str:
    """``[observer] reference``: "anchored" (the sliding observer's x1 re-anchored on the
    free-rolling wheel, ``ecu.reference_speed``; the default under the ``smc`` controller,
    whose probes give it the releases) or "model" (the sliding observer alone, as the
    paper's scenarios run it). Only the sliding observer has one."""
    default = "anchored" if kind == "sliding" and controller == "smc" else "model"
    ref = o.choice("reference", REFERENCES, default)
    if ref == "anchored" and kind != "sliding":
        raise o.error("reference", 'only feedback = "sliding" can be anchored')
    return ref


def build(kind: str, o: Section, ctrl: SlidingControllerParams, veh: VehicleData, anchored: bool = False,
          believed_lag_s: float = 0.0) -> Observer:  # fmt: skip
    """The observer of ``kind`` ("ekf" or "sliding") with its keys read from ``o``;
    ``anchored``: the sliding observer under the reference-speed logic, which is told the
    brake's believed lag and dead time ``believed_lag_s`` and, unless ``lag_search`` is 0,
    identifies the brake's own from the first application (``ecu.lag_bank``) within
    ``lag_search`` of it."""
    mu_p = o.number("mu_p_model", ctrl.mu_p_nominal, positive=True, max=2.0)
    lambda_p = o.number("lambda_p_model", ctrl.lambda_p, min=0.01, max=1.0)
    model = nominal_model(veh, mu_p, lambda_p)
    T = ctrl.period_s
    if kind == "ekf":
        d = EkfParams(model)
        p = EkfParams(
            model,
            q11=o.quantity("q11", "rad^2/s^3", d.q11, min=0.0),
            q22=o.quantity("q22", "rad^2/s^3", d.q22, min=0.0),
            r=o.quantity("r", "rad^2/s^2", d.r, positive=True),
            p0_11=o.quantity("p0_11", "rad^2/s^2", d.p0_11, positive=True),
            p0_22=o.quantity("p0_22", "rad^2/s^2", d.p0_22, positive=True),
            period_s=T,
        )
        o.done()
        return ExtendedKalmanFilter(p)
    d2 = SlidingObserverParams(model)
    h1 = o.quantity("h1", "1/s", float("nan")) if "h1" in o else None
    k1 = o.quantity("k1", "rad/s^2", float("nan")) if "k1" in o else None
    sp = SlidingObserverParams(
        model,
        h2=o.quantity("h2", "1/s", d2.h2, min=0.0),
        k2=o.quantity("k2", "rad/s^2", d2.k2, min=0.0),
        h1=h1,
        k1=k1,
        phi=o.quantity("phi", "rad/s", d2.phi, min=0.0),
        adapt=o.flag("adapt", d2.adapt),
        period_s=T,
        correct_x1=not anchored,
        gate=float("inf") if anchored else d2.gate,
        q_mu_p=1e-3 if anchored else d2.q_mu_p,
    )
    # The lag bank's candidates (ecu.lag_bank): the calibrated lag, then lag_step more each
    # up to lag_search more (24 ms: the envelope's 20 ms of lag and 5 ms of dead time), then
    # lag_step less each down to lag_search less, not below 0 (a brake faster than calibrated).
    search = o.quantity("lag_search", "s", 0.024, min=0.0, max=0.1)
    step = o.quantity("lag_step", "s", 0.004, positive=True, max=0.05)
    window = o.quantity("lag_window", "s", LagBankParams().window_s, positive=True, max=2.0)
    n = int(search / step + 1e-9)
    if n > MAX_LAG_STEPS:
        raise o.error("lag_step", f"lag_search / lag_step gives {n} steps each way, at most {MAX_LAG_STEPS}")
    o.done()
    if not anchored:
        return SlidingObserver(sp)
    lags = [believed_lag_s + i * step for i in range(n + 1)]
    lags += [believed_lag_s - i * step for i in range(1, n + 1) if believed_lag_s - i * step > -1e-9]
    inner = SlidingObserver(sp)
    bank = tuple(ReferenceSpeed(inner, ReferenceSpeedParams(T, torque_lag_s=max(0.0, lag))) for lag in lags)
    return bank[0] if len(bank) == 1 else LagBank(bank, LagBankParams(window_s=window))
