"""The brake's lag identified from the first application (``ecu.lag_bank``).

Under the SMC with the anchored reference speed the ECU runs one reference speed per
candidate lag for the first 0.1 s of braking and keeps the one that predicts the wheel
best: a brake slower than calibrated (the envelope's 0-20 ms of lag and 0-5 ms of dead
time, with the ECU calibrated at 0) otherwise makes x1_hat drift before the first release.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ecu.config import ecu_config
from ecu.core import EcuInput
from ecu.lag_bank import LagBank
from ecu.reference_speed import ReferenceSpeed
from scenarios.overrides import apply_overrides, load_with
from scenarios.reader import ScenarioError
from tools.analysis import metrics
from tools.sim.offline import bus_quantiser, simulate
from tools.sweep.runs import expand
from tools.sweep.spec import load_spec
from tools.verify.envelope import document

SPEC = Path(__file__).resolve().parents[1] / "tools" / "sweep" / "envelope.toml"


def _kept_lag(doc) -> tuple[float, bool]:
    """The lag [s] the bank keeps in a run of ``doc``, and whether the run stopped."""
    states = []
    run = simulate(doc, quantiser=bus_quantiser(), observe=states.append)
    bank = run.ecu_cfg.core.observer
    assert isinstance(bank, LagBank)
    last = states[-1].observer
    assert last.chosen >= 0 and len(last.states) == 1  # the window closed: one candidate left
    return bank.lag_s(last), run.stopped


def test_the_bank_is_the_smc_s_with_the_anchored_reference_and_its_candidates_span_the_envelope():
    obs = ecu_config(document("dry", ())).core.observer
    assert isinstance(obs, LagBank)
    assert obs.lags_s[0] == 0.0  # the calibrated lag first
    assert obs.lags_s[-1] == pytest.approx(0.024)  # 20 ms of lag and 5 ms of dead time
    assert all(b - a == pytest.approx(0.004) for a, b in zip(obs.lags_s, obs.lags_s[1:]))
    calibrated = ecu_config(document("dry", ('ecu.actuator.tau="10 ms"',))).core.observer
    assert isinstance(calibrated, LagBank)  # the calibrated lag first, then up, then down to 0
    assert calibrated.lags_s == pytest.approx((0.010, 0.014, 0.018, 0.022, 0.026, 0.030, 0.034, 0.006, 0.002))
    off = ecu_config(document("dry", ('observer.lag_search="0 ms"',))).core.observer
    assert isinstance(off, ReferenceSpeed)
    for kind in ("paper", "bangbang", "rule-based", "off"):  # the baselines keep their observers
        assert not isinstance(ecu_config(document("dry", (f'controller.kind="{kind}"',))).core.observer, LagBank)


@pytest.mark.parametrize("tau_ms, dead_ms", [(15, 4), (8, 2)])
def test_a_brake_slower_than_calibrated_is_found(tau_ms, dead_ms):
    """The ECU is calibrated with an ideal brake; the kept lag is within 4 ms below and
    8 ms above the plant's lag plus dead time (the one-period prediction also absorbs the
    loop's own delays, so the bank leans long; a lag believed 3 ms long cost the envelope
    sweep 8 stops within 10 % of the limit, 3 ms short 53)."""
    lag, stopped = _kept_lag(document("dry", (f'actuator.tau="{tau_ms} ms"', f'actuator.dead_time="{dead_ms} ms"')))
    true = (tau_ms + dead_ms) / 1000.0
    assert stopped and true - 0.004 <= lag <= true + 0.008


def test_an_ideal_brake_keeps_a_short_lag():
    lag, stopped = _kept_lag(document("wet", ()))
    assert stopped and lag <= 0.004


def _stop_ratio(doc, seed: int = 0) -> float:
    run = simulate(doc, quantiser=bus_quantiser(), seed=seed)
    c, cfg = run.columns, run.plant_cfg
    veh = cfg.vehicle
    assert run.stopped
    return metrics.stop_ratio(c, metrics.limit_on_road_m(cfg.v0_mps, cfg.road, veh.g, veh.C_v / veh.M_v))


@pytest.mark.parametrize("surface", ["dry", "snow"])
def test_a_brake_faster_than_calibrated_is_found_too(surface):
    """The ECU calibrated with 20 ms of lag, the brake ideal: the bank keeps at most 4 ms,
    and the stop is within 1 % of the limit (dry 1.006, snow 1.003; without the bank 1.029
    and 1.044; with a bank that searched upwards only, dry kept 44 ms and stopped at 1.075)."""
    doc = document(surface, ('ecu.actuator.tau="20 ms"',))
    lag, stopped = _kept_lag(doc)
    assert stopped and lag <= 0.004
    assert _stop_ratio(doc) <= 1.01
    assert _stop_ratio(apply_overrides(doc, ['observer.lag_search="0 ms"'])) > 1.02


def _draw(run_id: int):
    spec = load_spec(SPEC)
    run = next(r for r in expand(spec) if r.controller == "smc" and r.run_id == run_id)
    return run.document(spec.base), run.noise_seed


# Envelope sweep draws (ECU calibrated with an ideal brake) whose stop was more than 10 %
# past the limit without the bank: 35, dry, 1495 kg, 16 ms of lag and dead time, 5 ms
# period (1.139 without the bank, 1.055 with it until the slip law ran at the later rate
# past the target, 1.109 since: at 5 ms that rate is 1.8 q, and the stop's loss there is
# the rate's, not the bank's); 792, the paper's curve at lambda_p 0.18, 1329 kg, 16 ms,
# 1 ms period (1.244 without, 1.062 with).
@pytest.mark.parametrize("run_id,bound", [(35, 1.12), (792, 1.10)])
def test_envelope_draws_with_a_slow_brake_stop_shorter_with_the_bank(run_id, bound):
    doc, seed = _draw(run_id)
    with_bank = _stop_ratio(doc, seed)
    without = _stop_ratio(apply_overrides(doc, ['observer.lag_search="0 ms"']), seed)
    assert with_bank <= bound and without > 1.10 and without > with_bank + 0.02, (with_bank, without)


def test_the_estimate_in_the_window_is_the_best_candidate_s_and_a_dropout_predicts_them_all():
    core = ecu_config(document("dry", ('actuator.tau="15 ms"',))).core
    bank = core.observer
    assert isinstance(bank, LagBank)
    st = core.initial(83.0, 83.0)
    st, _ = core.step(st, EcuInput(83.0, True, 2500.0))
    st, _ = core.step(st, EcuInput(83.0, True, 2500.0))  # the brake not yet there: a slow one
    obs = st.observer
    assert obs.chosen == -1 and len(obs.states) == len(bank.lags_s)
    assert obs.best == min(range(len(obs.sse)), key=obs.sse.__getitem__) > 0
    assert (obs.x1, obs.x2) == (obs.states[obs.best].x1, obs.states[obs.best].x2)
    st, out = core.step(st, EcuInput(float("nan"), False, 2500.0))  # a drop-out: all predict
    assert len(st.observer.states) == len(bank.lags_s) and st.observer.sse == obs.sse


@pytest.mark.parametrize("key, value, words", [
    ("lag_search", '"-4 ms"', "lag_search"),
    ("lag_search", '"1 s"', "lag_search"),
    ("lag_step", '"0 ms"', "lag_step"),
    ("lag_window", '"fast"', "lag_window"),
    ("lag_step", '"0.1 ms"', "at most 25"),  # 240 steps each way
])  # fmt: skip
def test_bad_lag_keys_give_one_line_errors(key, value, words):
    with pytest.raises(ScenarioError) as e:
        ecu_config(load_with("dry", ['observer.feedback="sliding"', f"observer.{key}={value}"]))
    msg = str(e.value)
    assert words in msg and "\n" not in msg
