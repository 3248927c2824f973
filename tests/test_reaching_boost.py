"""The robust SMC's reaching boost (``ecu.robust_smc``; docs/MODEL.md, section 2.9): on the
approach from free rolling at the rate the believed delay allows, after it at twice the
law's rate."""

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


# The corner grid's dry cells the later rate moved most (1 ms period, the ECU calibrated
# at nominal): with the believed delay's rate throughout 1.041 and 1.070, now 1.025 and 1.045.
@pytest.mark.parametrize("name,bound", [("lag 20 ms + dead 5 ms", 1.033), ("r_w -10 %", 1.058)])
def test_the_later_rate_shortens_dry_stops_the_ecu_is_not_calibrated_for(name, bound):
    stopped, lock, ratio = corner("dry", CORNERS[name])
    assert stopped and lock <= metrics.LOCK_TOLERANCE_S and ratio <= bound, (stopped, lock, ratio)
