"""The ECU's nominal model of wheel and vehicle (eqs. 7-8 with f2 = 0), used by the
controller's f_hat (eq. 19) and by the observers (eqs. 27, 31-36).

States: x1 = w_v = v / r_w (vehicle angular speed) and x2 = w_w (wheel angular speed),
both in rad/s. Input u = T = T_e - T_b [N m]: braking means u < 0.
This is the ECU's belief, not the truth: its peak adhesion mu_p is a calibration value
(0.7 in the paper) and its parameters are the geometric means of their bounds (App. A).
"""

from __future__ import annotations

from dataclasses import dataclass

# Below this angular speed [rad/s] slip is not defined; the model clamps its divisor here.
MIN_SPEED_RADPS = 1e-3


def slip(x1: float, x2: float) -> float:
    """lambda = (x2 - x1) / max(x1, x2), eq. (3); negative while braking."""
    d = x1 if x1 > x2 else x2
    if d < MIN_SPEED_RADPS:
        d = MIN_SPEED_RADPS
    return (x2 - x1) / d


def slip_partials(x1: float, x2: float) -> tuple[float, float]:
    """(d lambda/d x1, d lambda/d x2) of eq. (3), on the branch that applies."""
    if x1 >= x2:  # braking, eq. (9): lambda = x2/x1 - 1
        d = max(x1, MIN_SPEED_RADPS)
        return -x2 / (d * d), 1.0 / d
    d = max(x2, MIN_SPEED_RADPS)  # driving: lambda = 1 - x1/x2
    return -1.0 / d, x1 / (d * d)


@dataclass(frozen=True, slots=True)
class NominalModel:
    """The ECU's model: the paper's symbols, each [unit].

    b1N = N_w N_v / (M_v r_w) [1/s^2], b2N = r_w N_v / J_w [1/s^2], b3 = 1 / J_w [1/(kg m^2)],
    a1 = C_v r_w / M_v [1/rad] so that f1(x1) = a1 x1^2, mu_p and lambda_p the peak of the
    nominal adhesion curve mu(lambda) = 2 mu_p lambda_p lambda / (lambda_p^2 + lambda^2).
    """

    b1N: float
    b2N: float
    b3: float
    a1: float
    mu_p: float
    lambda_p: float

    def mu(self, lam: float) -> float:
        """Nominal adhesion coefficient (the paper's curve, Sec. II)."""
        lp = self.lambda_p
        return 2.0 * self.mu_p * lp * lam / (lp * lp + lam * lam)

    def dmu(self, lam: float) -> float:
        """d mu / d lambda of the nominal curve."""
        lp2 = self.lambda_p * self.lambda_p
        l2 = lam * lam
        den = lp2 + l2
        return 2.0 * self.mu_p * self.lambda_p * (lp2 - l2) / (den * den)

    def f1(self, x1: float) -> float:
        """Wind drag per unit of vehicle angular speed, f1 = C_v r_w x1^2 / M_v (eq. 8)."""
        return self.a1 * x1 * x1

    def derivatives(self, x1: float, x2: float, u: float) -> tuple[float, float]:
        """(dx1/dt, dx2/dt) of eq. (7) with f2 = 0."""
        m = self.mu(slip(x1, x2))
        return -self.a1 * x1 * x1 + self.b1N * m, -self.b2N * m + self.b3 * u

    def jacobian(self, x1: float, x2: float) -> tuple[float, float, float, float]:
        """(F11, F12, F21, F22): Jacobian of eq. (7)'s f at (x1, x2), eq. (33)."""
        dmu = self.dmu(slip(x1, x2))
        dl1, dl2 = slip_partials(x1, x2)
        return (
            -2.0 * self.a1 * x1 + self.b1N * dmu * dl1,
            self.b1N * dmu * dl2,
            -self.b2N * dmu * dl1,
            -self.b2N * dmu * dl2,
        )
