"""Issue 12: truth and belief apart, dead time, long ECU periods, the controllers behind one
interface, the per-run metrics and ``abs-bench verify``'s catalogue and verdicts."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ecu.config import ecu_config
from plant_emulator.config import plant_config
from plant_emulator.plant import Plant
from plant_emulator.road import RoadProfile, RoadSegment
from scenarios.overrides import load_with
from scenarios.reader import ScenarioError
from tools.analysis import metrics
from tools.cli import main
from tools.sim.offline import bus_quantiser, simulate
from tools.verify.catalogue import catalogue
from tools.verify.runner import run_catalogue, trace_of

NOMINAL = ('ecu.vehicle.M_v="1500 kg"', 'ecu.vehicle.J_w="1.0 kg m^2"', 'ecu.vehicle.r_w="0.3 m"')


def test_the_ecu_reads_its_calibration_and_the_plant_the_truth():
    doc = load_with("dry", ['vehicle.M_v="1950 kg"', *NOMINAL])
    assert plant_config(doc).vehicle.M_v == pytest.approx(1950.0)
    ctrl = ecu_config(doc).core.controller.p
    assert ctrl.r_w_over_M_v == pytest.approx(0.3 / 1500.0)  # the ECU's car is the calibrated one
    # A key absent from [ecu.vehicle] is the plant's value.
    assert ecu_config(load_with("dry", ['vehicle.M_v="1950 kg"'])).core.controller.p.r_w_over_M_v == pytest.approx(0.3 / 1950)


@pytest.mark.parametrize("sets,words", [
    (['ecu.vehicle.M_v="-5 kg"'], "[ecu.vehicle] M_v: must be > 0"),
    (['ecu.vehicle.nosuch=1'], "[ecu.vehicle] nosuch: unknown key"),
    (['ecu.actuator.tau=10'], "[ecu.actuator] tau: missing unit"),
    (['ecu.vehicl.M_v="1 kg"'], "[ecu] vehicl: unknown key"),
    (['controller.kind="pid"'], "[controller] kind: 'pid' is not one of smc, paper, bangbang, rule-based, off"),
    (['actuator.dead_time="1 s"'], "[actuator] dead_time: must be <= 0.1"),
])  # fmt: skip
def test_bad_calibration_keys_get_one_line_errors(sets, words):
    with pytest.raises(ScenarioError) as exc:
        doc = load_with("dry", sets)
        plant_config(doc)
        ecu_config(doc)
    assert words in str(exc.value) and "\n" not in str(exc.value) and "--set" in str(exc.value)


def test_dead_time_delays_the_request_by_its_length():
    doc = load_with("dry", ['actuator.dead_time="5 ms"', 'initial.slip0=0.0'])
    plant = Plant(plant_config(doc))
    st = plant.initial()
    torques = []
    for _ in range(10):
        st, res = plant.advance(st, 1000.0)
        torques.append(res.brake_mean_nm)
    assert torques[:5] == [0.0] * 5 and torques[5] == pytest.approx(1000.0)


@pytest.mark.parametrize("period", ["10 ms", "20 ms"])
def test_long_ecu_periods_integrate_finely_and_stop(period):
    run = simulate(load_with("wet", [f'run.period="{period}"', 'observer.feedback="sliding"']), quantiser=bus_quantiser())
    assert run.stopped
    assert np.all(run.columns["substeps"] >= round(float(period.split()[0])))  # h <= 1 ms


@pytest.mark.parametrize("kind", ["smc", "paper", "bangbang", "rule-based", "off"])
def test_every_controller_runs_on_the_bus_with_the_same_diagnostics(kind):
    from tools.sim.lockstep import run_lockstep

    doc = load_with("wet", [f'controller.kind="{kind}"', 'observer.feedback="sliding"'])
    run = run_lockstep(doc)
    c = run.trace()
    assert metrics.stopped(c, 0.5)
    assert run.fault_memory is not None and run.ecu is not None and run.ecu.handled == len(c["t_s"])


def test_off_locks_the_wheel_and_the_smc_does_not():
    off = simulate(load_with("wet", ['controller.kind="off"', 'observer.feedback="sliding"'])).columns
    smc = simulate(load_with("wet", ['controller.kind="smc"', 'observer.feedback="sliding"'])).columns
    assert metrics.max_lock_s(off) > 1.0 and metrics.max_lock_s(smc) == 0.0
    assert metrics.stop_distance_m(smc) < metrics.stop_distance_m(off)


def test_metrics_on_a_made_up_trace():
    t = np.arange(0.0, 3.0, 0.001)
    v = np.maximum(0.0, 20.0 - 8.0 * t)
    lam = np.where((t > 1.0) & (t < 1.3), -1.0, -0.1)
    tr = {"t_s": t, "v_mps": v, "slip": lam, "distance_m": np.cumsum(v) * 0.001,
          "mode": np.ones_like(t), "slip_target": np.full_like(t, -0.1)}  # fmt: skip
    assert metrics.max_lock_s(tr) == pytest.approx(0.3, abs=0.002)
    assert metrics.braking_rate_z(tr, 9.81) == pytest.approx(8.0 / 9.81, rel=1e-3)
    assert metrics.limit_on_road_m(20.0, RoadProfile(0.8), 9.81, 0.0) == pytest.approx(400 / (2 * 0.8 * 9.81))
    assert metrics.limit_on_road_m(20.0, RoadProfile(0.8), 9.81, 0.4 / 1500.0) < 400 / (2 * 0.8 * 9.81)


def _integrated_stop_m(v0: float, road: RoadProfile, c: float, dt: float = 2e-5) -> float:
    """The limit's motion, M dv/dt = -(mu M g + C_v v^2), integrated step by step (midpoint)."""
    v, x, t = v0, 0.0, 0.0
    while v > 0.0:
        a = road.peak_at(t, x) * 9.81 + c * v * v
        h = min(dt, v / a) if a > 0.0 else dt
        x += (v - 0.5 * a * h) * h
        v, t = v - a * h, t + h
    return x


@pytest.mark.parametrize("road", [
    RoadProfile(0.8, "time", (RoadSegment(1.0, 1000.0, 0.2),)),  # the envelope's jump to 0.2
    RoadProfile(0.05, "time", (RoadSegment(1.0, 1000.0, 0.9),)),  # and to 0.9 from ice
    RoadProfile(0.8, "time", (RoadSegment(1.5, 2.0, 0.5),)),  # paper-fig6's icy patch
    RoadProfile(0.8, "time", (RoadSegment(0.5, 1.5, 0.1), RoadSegment(1.0, 3.0, 0.0))),  # overlapping; none at all
    RoadProfile(0.8, "distance", (RoadSegment(10.0, 20.0, 0.2), RoadSegment(15.0, 30.0, 0.5))),
], ids=["jump-low", "jump-high", "patch", "overlap-time", "distance"])  # fmt: skip
@pytest.mark.parametrize("c", [0.0, 0.4 / 1500])
def test_the_limit_on_a_changing_road_is_the_integrated_motion(road, c):
    assert metrics.limit_on_road_m(25.0, road, 9.81, c) == pytest.approx(_integrated_stop_m(25.0, road, c), rel=2e-5)


def test_the_limit_on_a_uniform_road_is_the_closed_form_and_no_adhesion_never_stops():
    c = 0.4 / 1500
    # M dv/dx = -(mu M g + C_v v^2) / v integrates to ln(1 + c v0^2 / (mu g)) / (2 c).
    assert metrics.limit_on_road_m(25.0, RoadProfile(0.8), 9.81, c) == pytest.approx(
        math.log1p(c * 25.0**2 / (0.8 * 9.81)) / (2 * c), rel=1e-12)
    frictionless = RoadProfile(0.8, "time", (RoadSegment(1.0, math.inf, 0.0),))
    assert metrics.limit_on_road_m(25.0, frictionless, 9.81, c) == math.inf


def test_the_road_peak_over_45_to_15_kmh_is_the_one_under_the_car_there():
    t = np.arange(0.0, 3.0, 0.001)
    v = np.maximum(0.0, 20.0 - 8.0 * t)  # 45 km/h at 0.94 s, 15 km/h at 1.98 s
    tr = {"t_s": t, "v_mps": v, "distance_m": np.cumsum(v) * 0.001}
    assert metrics.road_peak_over(tr, RoadProfile(0.8, "time", (RoadSegment(0.5, 9.0, 0.2),))) == 0.2
    assert metrics.road_peak_over(tr, RoadProfile(0.8)) == 0.8
    assert math.isnan(metrics.road_peak_over(tr, RoadProfile(0.8, "time", (RoadSegment(1.5, 9.0, 0.2),))))
    assert math.isnan(metrics.road_peak_over({**tr, "v_mps": np.full_like(t, 20.0)}, RoadProfile(0.8)))


def test_the_catalogue_names_and_the_lockstep_equals_the_cores():
    names = [t.name for t in catalogue()]
    assert "adhesion_utilisation_high" in names and "adhesion_utilisation_low" in names
    test = next(t for t in catalogue() if t.name == "adhesion_utilisation_high")
    bus, _ = trace_of(test, "smc", "lockstep")
    cores, _ = trace_of(test, "smc", "offline")
    assert np.array_equal(bus["v_mps"], cores["v_mps"])


def test_smc_adhesion_utilisation_is_at_least_0_90_on_both_surfaces():
    res = run_catalogue(["smc"], "lockstep", names=["adhesion_utilisation_high", "adhesion_utilisation_low"])
    assert all(r.verdict.value >= 0.90 and r.verdict.passed for r in res)


def test_verify_writes_json_and_markdown_and_exits_1_on_a_failure(tmp_path, capsys):
    # "off" locks the wheels: its no-lock test fails; the SMC's passes.
    rc = main(["verify", "--controller", "smc", "--controller", "off", "--test", "no_lock_high_40kmh", "--out", str(tmp_path)])
    doc = json.loads((tmp_path / "verify.json").read_text())
    assert rc == 1 and doc["passed"] is False
    verdicts = {t["controller"]: t for t in doc["tests"]}
    assert verdicts["smc"]["passed"] and not verdicts["off"]["passed"]
    assert set(verdicts["smc"]) >= {"name", "controller", "passed", "value", "limit", "unit"}
    assert "| no_lock_high_40kmh |" in (tmp_path / "verify.md").read_text()


@pytest.mark.parametrize("argv,words", [
    (["verify", "--test", "nosuch", "--out", "X"], "--test nosuch: no such test"),
    (["verify", "--set", "vehicle.M_v", "--out", "X"], "expected TABLE.KEY=VALUE"),
    (["sim", "--scenario", "dry", "--set", "ecu.vehicle.M_v=oops", "--out", "X"], "[ecu.vehicle] M_v"),
])  # fmt: skip
def test_bad_flags_get_one_line_errors(argv, words, capsys, tmp_path):
    argv = [a if a != "X" else str(tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err


def _holds(surface: str, name: str) -> None:
    from tools.verify.envelope import CORNERS, corner

    stopped, lock, ratio = corner(surface, CORNERS[name])
    assert stopped and lock <= metrics.LOCK_TOLERANCE_S and ratio <= 1.10, (stopped, lock, ratio)


# The worst corners the SMC holds (README, "Robustness envelope"): before the anchored
# reference speed each of these did not stop or locked the wheel for seconds.
@pytest.mark.parametrize("surface,name", [
    ("snow", "mass -20 %"),
    ("ice", "mass +30 %"),
    ("dry", "lag 20 ms + dead 5 ms"),
    ("wet", "noise 0.5 rad/s"),
    ("snow", "48-tooth wheel"),
    # 1.115 and 1.352 before the lag bank (ecu.lag_bank) read the brake's 25 ms
    ("wet", "lag 20 ms + dead 5 ms"),
    ("paper 0.30", "lag 20 ms + dead 5 ms"),
])  # fmt: skip
def test_envelope_worst_corners_hold(surface, name):
    """The stop completes, no lock above 15 km/h beyond 0.1 s, within 10 % of the limit."""
    _holds(surface, name)


# The paper's curve at the envelope's upper end of lambda_p, on a 0.8 road: the table of
# Burckhardt's surfaces targets 0.10 there (58 % of the peak, 1.70 x limit before the peak
# search); the search climbs to about 0.25. And dry asphalt's curve after a jump to 0.2,
# whose peak stays at 0.17 while the table targets snow's 0.06 (1.110 before).
@pytest.mark.parametrize("surface,name", [
    ("paper 0.30", "nominal"),
    ("paper 0.30", "ECU period 10 ms"),
    # 1.104 before the first exploration went 0.04 up on a slip held tightly on a high road
    ("paper 0.30", "mass -20 %"),
    ("dry", "jump to 0.2 at 1 s"),
])  # fmt: skip
def test_envelope_peak_search_corners_hold(surface, name):
    _holds(surface, name)


# The paper's curve at the envelope's lower end of lambda_p: the search's fit of the curve
# holds the target at 0.85-0.95 of its peak slip (before: the least target, 0.08, past the
# peak, 1.13-1.92 x limit), with a 48-tooth wheel and after adhesion jumps too.
@pytest.mark.parametrize("name", ["nominal", "48-tooth wheel", "jump to 0.2 at 1 s", "jump to 0.9 at 1 s"])
def test_envelope_paper_006_corners_hold(name):
    _holds("paper 0.06", name)


def test_paper_curve_at_lambda_p_0_06_completes_every_stop():
    """Not within 10 % in every corner (README), but the stop completes without a lock in
    the corners outside: a car unlike the calibration, the brake lag, the 10 ms period (the
    lag once kept the wheel locked: a plateau of the locked wheel was taken for the car's
    speed, and the ECU read the car as stopped)."""
    from tools.verify.envelope import CORNERS, corner

    for name in ("mass -20 %", "mass +30 %", "r_w +10 %", "lag 20 ms + dead 5 ms", "ECU period 10 ms", "noise 0.5 rad/s"):
        stopped, lock, ratio = corner("paper 0.06", CORNERS[name])
        assert stopped and lock <= metrics.LOCK_TOLERANCE_S and ratio < 2.0, (name, stopped, lock, ratio)


# Measured not to hold yet (README, "Robustness envelope"): at lambda_p 0.06 a mass and a
# wheel radius unlike the calibration (the speed estimate drifts until the first anchor,
# and a slip a few per cent off costs most on a curve that peaks at 0.06; the lighter car
# since the law runs at the later rate past the target, 1.099 -> 1.159), the
# brake lag and the 10 ms period (the lag bank keeps 16 ms there, an ideal brake read
# through the period's own delay). The brake lag on wet asphalt and at lambda_p 0.30 holds
# since the lag bank; at lambda_p 0.30 the lighter car and the jumps since the first
# exploration goes further on a slip held tightly on a high road.
FAILING: frozenset[tuple[str, str]] = frozenset(
    [("paper 0.06", n) for n in ("mass -20 %", "mass +30 %", "r_w -10 %", "r_w +10 %", "lag 20 ms + dead 5 ms",
                                 "ECU period 10 ms")]
)  # fmt: skip


def _failing(surface: str, name: str) -> bool:
    return (surface, name) in FAILING


def _grid() -> list:
    from tools.verify.envelope import CORNERS, SURFACES

    # Strict: a change that makes a failing cell hold, or breaks another, shows here.
    return [pytest.param(s, n, marks=pytest.mark.xfail(strict=True, reason="measured outside the envelope"))
            if _failing(s, n) else (s, n) for n in CORNERS for s in SURFACES]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("surface,name", _grid())
def test_envelope_full_grid(surface, name):
    """Every corner of tools/verify/envelope.py on every surface."""
    _holds(surface, name)
