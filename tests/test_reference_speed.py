"""The anchored reference speed (ecu/reference_speed.py) and the robust SMC's fit of the
paper's curve (ecu/robust_smc.py): what each learns, on the plant, with the ECU's
calibration at nominal (tools/verify/envelope.py's corners)."""

from __future__ import annotations

import numpy as np
import pytest

from ecu.config import ecu_config
from ecu.core import EcuState
from ecu.lag_bank import LagBankState
from ecu.reference_speed import ReferenceSpeedState
from ecu.robust_smc import NO_FIT, RobustSmc, RobustSmcState, fit_add
from tools.sim.offline import bus_quantiser, simulate
from tools.verify.envelope import CORNERS, document


def _kappas(surface: str, sets: tuple[str, ...]) -> list[float]:
    """The reference speed's deceleration scale after each anchor that moved it."""
    seen: list[float] = []

    def observe(st: EcuState) -> None:
        obs = st.observer  # the reference speed's, or the lag bank's (ecu.lag_bank): its estimate's kappa
        assert isinstance(obs, (ReferenceSpeedState, LagBankState))
        if not seen or obs.kappa != seen[-1]:
            seen.append(obs.kappa)

    simulate(document(surface, sets), quantiser=bus_quantiser(), observe=observe)
    return seen[1:]  # the first entry is the initial 1.0


@pytest.mark.parametrize("surface,name,mass", [
    ("paper 0.06", "mass +30 %", 1950.0),
    ("paper 0.30", "mass -20 %", 1200.0),
    ("dry", "mass +30 %", 1950.0),
])  # fmt: skip
def test_the_first_anchor_learns_the_cars_deceleration_scale(surface, name, mass):
    """kappa = b1N/b2N as it is over as calibrated = 1500 kg / M_v, learnt within 2 % at the
    first anchor: the drift is taken from x1 as integrated since the start, not from x1
    after the spin-up pulled it to the wheel (before: 0.992 for 0.769 on the paper's 0.06)."""
    kappas = _kappas(surface, CORNERS[name])
    assert kappas, "no anchor in the stop"
    assert kappas[0] == pytest.approx(1500.0 / mass, rel=0.02), kappas[:3]


def test_a_wheel_that_never_spins_up_is_no_plateau():
    """A release in which the wheel stays locked (a brake slower than believed, still
    applied) reads a flat 0: x1 must not be anchored there (before, after a long stretch
    without an anchor, it was, and the ECU read the car as stopped and handed the locked
    wheel to the driver)."""
    doc = document("dry", ())
    obs = ecu_config(doc).core.observer
    st = obs.initial(80.0, 80.0)
    y = 80.0
    for _ in range(2000):  # braking from 80 to about 20 rad/s without a release
        y -= 0.03
        st, _est = obs.step(st, y * 0.9, -1000.0)
    before = st.x1
    assert before > 15.0
    for _ in range(200):  # released, the wheel locked
        st, est = obs.step(st, 0.0, 0.0)
        assert est.x1 > 0.5 * before, est.x1


def test_a_low_plateau_the_wheel_rose_to_is_no_anchor_either():
    """A wheel that rose from a lock to a flat reading far below x1 (a brake slower than
    believed still holding it, or a tone wheel at a few rad/s, whose edges come tens of ms
    apart) is not at the car's speed: x1 must not be anchored there (an envelope draw, the
    paper's curve at lambda_p 0.06 with 9 ms of unknown lag: x1 was set to 2.9 rad/s at 20
    m/s, and the ECU handed the locked wheel to the driver for 2.2 s)."""
    doc = document("dry", ())
    obs = ecu_config(doc).core.observer
    st = obs.initial(80.0, 80.0)
    y = 80.0
    for _ in range(2000):
        y -= 0.03
        st, _est = obs.step(st, y * 0.9, -1000.0)
    before = st.x1
    for _ in range(20):  # released, the wheel still locked
        st, est = obs.step(st, 0.0, 0.0)
    for _ in range(200):  # then read flat at 3 rad/s
        st, est = obs.step(st, 3.0, 0.0)
        assert est.x1 > 0.5 * before, est.x1


def _release_periods(ctl: RobustSmc, x1: float, x2: float) -> int:
    """The periods a release lasts with the wheel read flat at x2 and the estimate at x1."""
    st = RobustSmcState(n_rel=1, x2_f=x2, x2_top=x2)
    for n in range(1, 1000):
        st, out = ctl.step(st, x1, x2, -0.1, mu_road=0.8)
        if out.brake_torque_nm > 0.0:
            return n
    return 1000


def test_a_release_outlasts_a_brake_slower_than_believed():
    """A wheel read flat below the estimate may still be held by the brake (20 ms of lag the
    ECU does not know): the release lasts late_s. Ended on the first flat stretch, as before,
    it anchored nothing (an envelope draw, dry with 17 ms of unknown lag: a 15 ms release,
    the estimate 6 % high drifted on to 12 %). A wheel flat at the estimate ends it early."""
    ctl = ecu_config(document("dry", ())).core.controller
    assert isinstance(ctl, RobustSmc)
    late = round(ctl.r.late_s / ctl.p.period_s)
    assert _release_periods(ctl, 50.0, 45.0) >= late - 1
    assert _release_periods(ctl, 50.0, 50.0) < late / 2


def test_a_release_is_not_ended_by_a_wheel_flat_below_half_the_estimate():
    """Below half the speed estimate a flat wheel is one coming up slowly from deep slip past
    a low peak (the 0.06 curve holds 13 % of its peak at -0.9; the observer does not anchor
    there either): the release runs to max_release_s. Ended at late_s, the low-speed hold's
    brake came back on a wheel at -0.8 slip, which locked again and cut the hold, four times
    in an envelope draw (to half the road's peak force, tests/test_low_speed.py)."""
    ctl = ecu_config(document("dry", ())).core.controller
    assert isinstance(ctl, RobustSmc)
    late = round(ctl.r.late_s / ctl.p.period_s)
    longest = round(ctl.r.max_release_s / ctl.p.period_s)
    assert _release_periods(ctl, 50.0, 20.0) >= longest
    assert _release_periods(ctl, 50.0, 26.0) < late + 20  # above half: late_s as before


@pytest.mark.parametrize("lambda_p", [0.06, 0.17, 0.30])
def test_the_fit_finds_the_papers_peak_from_points_below_it(lambda_p):
    def mu(lam: float) -> float:
        return 2.0 * 0.8 * lambda_p * lam / (lambda_p**2 + lam**2)

    fit = NO_FIT
    for frac in (0.5, 0.65, 0.8, 0.7):
        fit = fit_add(fit, frac * lambda_p, mu(frac * lambda_p), 0.7, 0.005)
    assert fit[5] == pytest.approx(lambda_p, rel=1e-6)


def test_the_fit_needs_three_points_apart():
    fit = NO_FIT
    for _ in range(5):  # the same slip: no line
        fit = fit_add(fit, 0.05, 0.78, 0.7, 0.005)
    assert fit[5] == 0.0
    fit = fit_add(fit_add(NO_FIT, 0.04, 0.74, 0.7, 0.005), 0.05, 0.79, 0.7, 0.005)
    assert fit[5] == 0.0  # two points: not yet


def test_the_search_holds_the_papers_006_curve_just_below_its_peak():
    """The target from the fit: within 0.85-0.95 of the peak slip 0.06 while the car still
    rolls fast (before: at the least target, 0.08, past the peak, and the slip swung)."""
    run = simulate(document("paper 0.06", ()), quantiser=bus_quantiser())
    c = run.columns
    mid = (c["t_s"] > 1.0) & (c["v_mps"] > 8.0)
    target = float(np.median(-c["slip_target"][mid]))
    assert 0.045 <= target <= 0.06, target


def _first_exploration(surface: str) -> float:
    """The peak search's first move of the slip target (its first jump of more than 0.01)."""
    run = simulate(document(surface, ()), quantiser=bus_quantiser())
    target = -run.columns["slip_target"]
    jumps = np.diff(target)
    k = int(np.argmax(np.abs(jumps) > 0.01))
    assert abs(jumps[k]) > 0.01, "the target never moved"
    return float(jumps[k])


@pytest.mark.parametrize("surface,step", [
    ("paper 0.30", 0.04),  # the slip error's mean below 0.003 on a road read above 0.4
    ("dry", 0.04),
    ("paper 0.06", 0.02),  # past the peak the slip swings: the short step
    ("snow", 0.02),  # a low road
])  # fmt: skip
def test_the_first_exploration_goes_further_on_a_high_road_held_tightly(surface, step):
    """The paper's curve on a 0.8 road peaks anywhere from 0.06 to 0.30: where the slip is
    held tightly at the table's target (the curve's stable side) the first exploration is
    0.04, else 0.02 (0.04 everywhere made ice's verify stop longer than the paper
    controller's, and the paper's curve at 0.06 after the jump to 0.2 1.115 x limit)."""
    assert _first_exploration(surface) == pytest.approx(step, abs=2e-3)
