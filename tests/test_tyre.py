import math

import numpy as np
import pytest

from plant_emulator.tyre import BURCKHARDT_SURFACES, BurckhardtCurve, PaperCurve

LAMS = np.linspace(-1, 1, 2001)


@pytest.mark.parametrize("curve", [PaperCurve(0.17), PaperCurve(0.25), *BURCKHARDT_SURFACES.values()], ids=repr)
def test_mu_is_odd(curve):
    for lam in LAMS:
        assert curve.mu(-lam, 0.8) == pytest.approx(-curve.mu(lam, 0.8), abs=1e-15)


@pytest.mark.parametrize("lambda_p", [0.1, 0.17, 0.3])
def test_paper_curve_peaks_at_lambda_p(lambda_p):
    curve = PaperCurve(lambda_p)
    mu = np.array([curve.mu(l, 0.8) for l in LAMS])
    i = int(np.argmax(mu))
    assert LAMS[i] == pytest.approx(lambda_p, abs=1e-3)
    assert mu[i] == pytest.approx(0.8, abs=1e-6)
    assert curve.mu(-lambda_p, 0.8) == pytest.approx(-0.8)


@pytest.mark.parametrize("name,peak,slip", [("dry", 1.17, 0.17), ("wet", 0.80, 0.13), ("snow", 0.19, 0.06), ("ice", 0.05, 0.03)])
def test_burckhardt_peaks(name, peak, slip):
    c = BURCKHARDT_SURFACES[name]
    assert c.natural_peak == pytest.approx(peak, abs=0.01)
    assert c.peak_slip == pytest.approx(slip, abs=0.006)
    # Scaled to a road peak, the maximum moves to that peak at the same slip.
    assert max(c.mu(l, 0.5) for l in LAMS) == pytest.approx(0.5, abs=1e-3)


def test_slope0_matches_finite_difference():
    for c in (PaperCurve(0.17), BurckhardtCurve(1.2801, 23.99, 0.52)):
        h = 1e-7
        assert c.slope0(0.8) == pytest.approx((c.mu(h, 0.8) - c.mu(-h, 0.8)) / (2 * h), rel=1e-5)
        assert math.isfinite(c.slope0(0.8))
