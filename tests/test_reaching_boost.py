"""The robust SMC's reaching boost (``ecu.robust_smc``; docs/MODEL.md, section 2.9): on the
approach from free rolling at the rate the believed delay allows, after it at twice the
law's rate; past the target by more than phi the law at that later rate too."""

from __future__ import annotations

import dataclasses

import pytest

from ecu.config import ecu_config
from ecu.robust_smc import RobustSmc, RobustSmcState
from tools.analysis import metrics
from tools.verify.envelope import CORNERS, corner, document

X1 = 80.0  # rad/s: 24 m/s
MU_ROAD = 1.17  # dry's peak: the table's target 0.95 x 0.17


def _request(ctl: RobustSmc, n_ok: int, slip: float) -> float:
    """The torque request [N m] at |slip| ``slip``, ``n_ok`` periods after the start."""
    _, out = ctl.step(RobustSmcState(n_ok=n_ok), X1, X1 * (1.0 - slip), -0.1, 0.0, None, MU_ROAD)
    return out.brake_torque_nm


def test_the_believed_delays_rate_only_on_the_approach_from_free_rolling():
    """0.04 short of the target (phi 0.02 beyond the layer): within search_start_s of the
    start the boost is the believed delay's rate times the slip error beyond phi, after it
    twice the law's. The believed delay's rate throughout turned the slip's swing under a
    brake slower than believed into a limit cycle (an envelope draw on dry's curve scaled
    to 0.2 with 8 ms of lag and 2.6 ms of dead time: requests from 33 to 530 N m around the
    200 N m that holds the slip, the slip from 0.04 to 0.18)."""
    ctl = ecu_config(document("dry", ())).core.controller
    assert isinstance(ctl, RobustSmc)
    plain = RobustSmc(ctl.p, dataclasses.replace(ctl.r, reach_boost=False))
    slip = 0.95 * 0.170 - 0.04
    over = 0.04 - ctl.r.phi
    gain = X1 / ctl.model.b3
    late = round(ctl.r.search_start_s / ctl.p.period_s) + 1
    early_boost = _request(ctl, 0, slip) - _request(plain, 0, slip)
    late_boost = _request(ctl, late, slip) - _request(plain, late, slip)
    assert early_boost == pytest.approx(gain * ctl.q_reach * over, rel=1e-6)
    assert late_boost == pytest.approx(gain * 2.0 * ctl.q * over, rel=1e-6)
    assert late_boost < 0.5 * early_boost


def test_past_the_target_the_law_runs_at_the_later_rate():
    """0.04 past the target: the request falls by the later rate less the law's own, times
    the slip error beyond phi (the law's q below it), at the start and after it alike;
    without ``deep_late`` not at all. Nearer the peak the wheel's slip dynamics lose their
    damping: on the paper's curve at lambda_p 0.06 the wheel ran away past the peak at
    constant torque in 40 ms while the law took off 100 N m (an envelope draw at 7 m/s)."""
    ctl = ecu_config(document("dry", ())).core.controller
    assert isinstance(ctl, RobustSmc)
    plain = RobustSmc(ctl.p, dataclasses.replace(ctl.r, deep_late=False))
    slip = 0.95 * 0.170 + 0.04
    over = 0.04 - ctl.r.phi
    gain = X1 / ctl.model.b3
    late = round(ctl.r.search_start_s / ctl.p.period_s) + 1
    assert ctl.q_deep == pytest.approx(ctl.q, rel=1e-9)  # 1 ms: the later rate is 2 q
    for n_ok in (0, late):
        dump = _request(plain, n_ok, slip) - _request(ctl, n_ok, slip)
        assert dump == pytest.approx(gain * ctl.q_deep * over, rel=1e-6)
    short = 0.95 * 0.170 - 0.04  # short of the target: the boost alone, as before
    assert _request(ctl, late, short) == _request(plain, late, short)


# The corner grid's dry cells the later rate moved most (1 ms period, the ECU calibrated
# at nominal): with the believed delay's rate throughout 1.041 and 1.070, 1.025 and 1.045
# with the later rate, 1.031 and 1.049 with it past the target too.
@pytest.mark.parametrize("name,bound", [("lag 20 ms + dead 5 ms", 1.033), ("r_w -10 %", 1.058)])
def test_the_later_rate_shortens_dry_stops_the_ecu_is_not_calibrated_for(name, bound):
    stopped, lock, ratio = corner("dry", CORNERS[name])
    assert stopped and lock <= metrics.LOCK_TOLERANCE_S and ratio <= bound, (stopped, lock, ratio)


def test_the_later_rate_past_the_target_shortens_the_heavier_cars_stop_on_lambda_p_0_06():
    """lambda_p 0.06 with the car 30 % heavier than calibrated, 1 ms (outside 10 % still, a
    strict xfail of the grid): 1.248 x limit at q past the target, 1.204 at the later rate.
    One cell, which any change in the loop moves by chance; the envelope sweeps measure it
    (README, "Envelope results")."""
    stopped, lock, ratio = corner("paper 0.06", CORNERS["mass +30 %"])
    assert stopped and lock <= metrics.LOCK_TOLERANCE_S and ratio <= 1.23, (stopped, lock, ratio)
