"""Adhesion curves mu(lambda): the tyre-road friction coefficient against wheel slip.

Both curves are odd in lambda (braking gives lambda < 0 and mu < 0) and are scaled so
that their peak equals the road's peak adhesion ``mu_peak`` at the current position:
that is how a road profile (an icy patch) changes the curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scenarios.common import BURCKHARDT_COEFFS


@dataclass(frozen=True, slots=True)
class PaperCurve:
    """The paper's curve (Sec. II): mu = 2 mu_p lambda_p lambda / (lambda_p^2 + lambda^2).

    Its peak is mu_p at |lambda| = lambda_p; mu_p is the road's peak adhesion.
    """

    lambda_p: float

    @property
    def peak_slip(self) -> float:
        return self.lambda_p

    def slope0(self, mu_peak: float) -> float:
        """d mu / d lambda at lambda = 0, the curve's steepest point."""
        return 2.0 * mu_peak / self.lambda_p

    def mu(self, lam: float, mu_peak: float) -> float:
        lp = self.lambda_p
        return 2.0 * mu_peak * lp * lam / (lp * lp + lam * lam)


@dataclass(frozen=True, slots=True)
class BurckhardtCurve:
    """Burckhardt's curve mu = c1 (1 - exp(-c2 |lambda|)) - c3 |lambda|, odd-extended.

    Coefficients from M. Burckhardt, "Fahrwerktechnik: Radschlupf-Regelsysteme",
    Vogel, 1993, as tabulated in U. Kiencke and L. Nielsen, "Automotive Control
    Systems", Springer, 2nd ed. 2005, Table 7.1. The curve is scaled by
    mu_peak / natural_peak, so a road profile can move its peak.
    """

    c1: float
    c2: float
    c3: float

    @property
    def peak_slip(self) -> float:
        """Slip of the maximum: d mu/d lambda = c1 c2 exp(-c2 l) - c3 = 0."""
        if self.c3 <= 0:
            return 1.0
        return min(1.0, math.log(self.c1 * self.c2 / self.c3) / self.c2)

    @property
    def natural_peak(self) -> float:
        lam = self.peak_slip
        return self.c1 * (1.0 - math.exp(-self.c2 * lam)) - self.c3 * lam

    def slope0(self, mu_peak: float) -> float:
        """d mu / d lambda at lambda = 0, the curve's steepest point."""
        return (self.c1 * self.c2 - self.c3) * mu_peak / self.natural_peak

    def mu(self, lam: float, mu_peak: float) -> float:
        a = -lam if lam < 0 else lam
        m = (self.c1 * (1.0 - math.exp(-self.c2 * a)) - self.c3 * a) * (mu_peak / self.natural_peak)
        return -m if lam < 0 else m


# Burckhardt's surfaces (the table and its source: scenarios.common.BURCKHARDT_COEFFS).
BURCKHARDT_SURFACES: dict[str, BurckhardtCurve] = {name: BurckhardtCurve(*c) for name, c in BURCKHARDT_COEFFS.items()}

AdhesionCurve = PaperCurve | BurckhardtCurve
