"""Sliding-mode wheel-slip controller, braking case (Sec. III, eqs. 14-25; App. A).

Slip dynamics (14)-(15): d lambda/dt = f + b u with
    f = ((1 + lambda) f1(x1) - f2(x2) - [b2N + (1 + lambda) b1N] mu(lambda)) / x1,  b = b3 / x1,
u = T = T_e - T_b the wheel torque. Sliding variable (16): s = lambda - lambda_d.
Control (17)-(19), (25): u = b_hat^-1 (u_hat - k isat(s)), u_hat = -f_hat + d lambda_d/dt.
Gain (20): k >= beta (F + eta) + (beta - 1) |u_hat|, |f - f_hat| <= F (App. A, A14-A15).

Discrete at the ECU period T with zero-order hold. Three choices the paper leaves open,
each explained in docs/MODEL.md, section 2: the boundary layer with integral (23)-(24),
with a = 1 and b = (k/phi) / (4 zeta^2), the integral carried as its contribution z and
frozen outside the layer (section 2.5); the discrete limit k <= max_gain_kT_over_phi *
phi / T (section 2.6); anti-windup by conditional integration (section 2.7). App. A's
bound F as implemented: section 2.4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .model import MIN_SPEED_RADPS, NominalModel, slip


@dataclass(frozen=True, slots=True)
class Bounds:
    """A parameter known within [lo, hi] (App. A): estimate sqrt(lo hi) (A6), beta = sqrt(hi/lo) (A11)."""

    lo: float
    hi: float

    @classmethod
    def around(cls, nominal: float, uncertainty: float) -> "Bounds":
        return cls(nominal * (1.0 - uncertainty), nominal * (1.0 + uncertainty))

    @property
    def estimate(self) -> float:
        return math.sqrt(self.lo * self.hi)

    @property
    def beta(self) -> float:
        return math.sqrt(self.hi / self.lo) if self.lo > 0 else 1.0


@dataclass(frozen=True, slots=True)
class SlidingControllerParams:
    """b1N, b2N, b3, C_v: parameter bounds (App. A); a1 = f1(x1) / x1^2 per C_v [1/rad per kg/m];
    mu_p_nominal, lambda_p: the nominal adhesion curve; mu_p_min/max: its peak's bounds for F;
    eta [1/s] reaching rate (21); phi boundary-layer width (slip units); zeta in-layer damping;
    T_max [N m]; period_s; max_gain_kT_over_phi the discrete limit on k."""

    b1N: Bounds
    b2N: Bounds
    b3: Bounds
    C_v: Bounds
    r_w_over_M_v: float  # f1 = C_v r_w x1^2 / M_v: r_w / M_v [m/kg]
    mu_p_nominal: float
    lambda_p: float
    mu_p_min: float
    mu_p_max: float
    eta: float
    phi: float
    zeta: float
    T_max: float
    period_s: float
    max_gain_kT_over_phi: float = 1.0

    def nominal_model(self) -> NominalModel:
        """The estimates of App. A as the ECU's model (used by the observers too)."""
        return NominalModel(
            b1N=self.b1N.estimate,
            b2N=self.b2N.estimate,
            b3=self.b3.estimate,
            a1=self.C_v.estimate * self.r_w_over_M_v if self.C_v.hi > 0 else 0.0,
            mu_p=self.mu_p_nominal,
            lambda_p=self.lambda_p,
        )


class ControllerState:
    __slots__ = ("z",)

    z: float  # integral contribution int (k b / phi) s dt [1/s]

    def __init__(self, z: float = 0.0) -> None:
        self.z = z


class ControllerOutput:
    __slots__ = ("brake_torque_nm", "s", "slip", "k", "k_limited", "saturated", "target")

    brake_torque_nm: float  # T_b requested, 0..limit
    s: float  # sliding variable (16)
    slip: float  # lambda from the estimates
    k: float  # switching gain used
    k_limited: bool  # the discrete limit on k was active
    saturated: bool  # the request was clipped at 0 or at the limit
    target: float  # the slip target the controller chose itself (NaN: the scheduled one)

    def __init__(
        self,
        brake_torque_nm: float,
        s: float,
        slip: float,
        k: float,
        k_limited: bool,
        saturated: bool,
        target: float = float("nan"),
    ) -> None:
        self.target = target
        self.brake_torque_nm = brake_torque_nm
        self.s = s
        self.slip = slip
        self.k = k
        self.k_limited = k_limited
        self.saturated = saturated


class SlidingController:
    """The controller; ``step`` is a pure function of its arguments."""

    def __init__(self, p: SlidingControllerParams):
        self.p = p
        self.model = p.nominal_model()
        # Relative bound of the adhesion error: |mu - mu_hat| <= dmu_rel |mu_hat| for any
        # peak in [mu_p_min, mu_p_max] of the same shape.
        dmu_rel = max(p.mu_p_max - p.mu_p_nominal, p.mu_p_nominal - p.mu_p_min) / p.mu_p_nominal
        self._k_max = p.max_gain_kT_over_phi * p.phi / p.period_s
        m = self.model
        # A15 is linear in |mu_hat| once the bounds are fixed: F = (c_drag |1 + lambda| x1^2
        # + (c_wheel + c_vehicle |1 + lambda|) |mu_hat|) / x1. The constants are folded here,
        # once, so the per-period step does no square roots.
        self._c_drag = (p.C_v.beta - 1.0) * m.a1
        self._c_wheel = (p.b2N.beta * dmu_rel + p.b2N.beta - 1.0) * m.b2N
        self._c_vehicle = (p.b1N.beta * dmu_rel + p.b1N.beta - 1.0) * m.b1N
        self._beta3 = p.b3.beta
        self._in_gain = p.period_s / (4.0 * p.zeta * p.zeta)  # T / (4 zeta^2), for dz of (24)

    def initial(self) -> ControllerState:
        """No integral at the start of control."""
        return ControllerState()

    def bound_F(self, x1: float, lam: float, mu_hat: float) -> float:
        """F(x) >= |f - f_hat| (App. A, A15), with f2 neglected (set to zero): the drag term
        (beta_C - 1) C_v_hat r_w x1^2 / M_v, the wheel term beta_2 b2N_hat |mu - mu_hat| +
        (beta_2 - 1) b2N_hat |mu_hat| and the vehicle term likewise with b1N, over x1."""
        one_l = abs(1.0 + lam)
        amu = abs(mu_hat)
        return (self._c_drag * one_l * x1 * x1 + (self._c_wheel + self._c_vehicle * one_l) * amu) / x1

    def step(
        self,
        st: ControllerState,
        x1: float,
        x2: float,
        lambda_d: float,
        dlambda_d: float = 0.0,
        limit_nm: float | None = None,
        mu_road: float = float("nan"),
    ) -> tuple[ControllerState, ControllerOutput]:
        """One period: states (estimates) in, brake torque request out.

        ``limit_nm`` caps the request below T_max (the driver's demand: an ABS only
        lowers the pressure the driver asks for). ``mu_road`` is not used: the paper's
        controller keeps its nominal curve (``ecu.controller`` interface).
        """
        p, m = self.p, self.model
        lim = p.T_max if limit_nm is None or limit_nm > p.T_max else limit_nm
        if lim < 0.0:
            lim = 0.0
        x1c = x1 if x1 > MIN_SPEED_RADPS else MIN_SPEED_RADPS
        lam = slip(x1, x2)
        s = lam - lambda_d
        mu_hat = m.mu(lam)
        f_hat = ((1.0 + lam) * m.a1 * x1c * x1c - (m.b2N + (1.0 + lam) * m.b1N) * mu_hat) / x1c  # (15)
        b_hat = m.b3 / x1c
        u_hat = -f_hat + dlambda_d  # (19)
        beta3 = self._beta3
        k = beta3 * (self.bound_F(x1c, lam, mu_hat) + p.eta) + (beta3 - 1.0) * abs(u_hat)  # (20)
        k_limited = k > self._k_max
        if k_limited:
            k = self._k_max
        inside = -p.phi < s < p.phi
        kisat = (k / p.phi) * s + st.z if inside else (k if s > 0 else -k) + st.z  # k * isat, (23)
        u = (u_hat - kisat) / b_hat  # (25)
        brake = -u
        saturated = brake < 0.0 or brake > lim
        z = st.z
        into_sat = (brake > lim and s > 0.0) or (brake < 0.0 and s < 0.0)
        out_of_sat = (brake < 0.0 and s > 0.0) or (brake > lim and s < 0.0)
        # Integrate inside the layer unless that winds further into saturation; outside it
        # only to unwind a stale z that holds the torque at a limit against s (the brake
        # released while the slip is far above target), at the layer's edge rate.
        if (inside and not into_sat) or (not inside and out_of_sat):
            kp = k / p.phi
            e = s if inside else (p.phi if s > 0.0 else -p.phi)
            z += kp * kp * self._in_gain * e  # dz/dt = (k b / phi) s = (k/phi)^2 / (4 zeta^2) s, (24)
        brake = 0.0 if brake < 0.0 else (lim if brake > lim else brake)
        return ControllerState(z), ControllerOutput(brake, s, lam, k, k_limited, saturated)
