import math

import numpy as np
import pytest

from plant_emulator.actuator import BrakeActuator
from plant_emulator.dynamics import make_rhs, rk4_step, slip
from plant_emulator.plant import Driver, Plant, PlantConfig
from plant_emulator.road import RoadProfile, RoadSegment
from plant_emulator.sensor import SensorStatus, WheelSpeedSensor
from plant_emulator.tyre import PaperCurve
from scenarios.common import VehicleData

from .helpers import run_builtin

CAR = VehicleData(J_w=1.0, r_w=0.3, M_v=1500.0, N_w=4, N_v=1500 * 9.81 / 4, C_v=0.0, g=9.81)


def config(**kw) -> PlantConfig:
    base = dict(
        vehicle=CAR, curve=PaperCurve(0.17), road=RoadProfile(0.8), actuator=BrakeActuator(2000.0),
        sensor=WheelSpeedSensor(), driver=Driver(0.0), v0_mps=25.0, slip0=0.0, period_s=1e-3,
    )  # fmt: skip
    base.update(kw)
    return PlantConfig(**base)


def integrate(h: float, t_end: float, brake: float = 900.0) -> tuple[float, float]:
    x1, x2 = 20 / 0.3, 0.95 * 20 / 0.3
    f = make_rhs(CAR, PaperCurve(0.17))
    for _ in range(round(t_end / h)):
        x1, x2, _ = rk4_step(f, x1, x2, 0.8, brake, 1.0, h)
    return x1, x2


def test_rk4_error_falls_16x_when_step_halves():
    ref = integrate(1e-5, 0.04)
    errs = [abs(integrate(h, 0.04)[1] - ref[1]) for h in (2e-3, 1e-3, 5e-4)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    for r in ratios:
        assert 12 < r < 20, (errs, ratios)


@pytest.mark.parametrize("drag", [0.0, 0.4])
def test_free_rolling_wheel_keeps_zero_slip(drag):
    veh = VehicleData(1.0, 0.3, 1500.0, 4, CAR.N_v, drag, 9.81)
    plant = Plant(config(vehicle=veh))
    st = plant.initial()
    for _ in range(3000):
        st, _ = plant.advance(st, 0.0)
        assert abs(plant.slip(st)) < 1e-4
    if drag:
        assert plant.speed_mps(st) < 25.0  # drag slowed the car, and the wheel followed it
    else:
        assert plant.speed_mps(st) == pytest.approx(25.0, abs=1e-12)


def test_locked_wheel_does_not_turn_backwards():
    plant = Plant(config())
    st = plant.initial()
    for _ in range(500):
        st, _ = plant.advance(st, 2000.0)
        assert st.x2 >= 0.0
    assert st.x2 == 0.0 and slip(st.x1, st.x2) == -1.0


@pytest.mark.parametrize("name", ["paper-fig5", "paper-fig6", "dry", "wet", "snow"])
def test_deceleration_never_exceeds_adhesion_limit_plus_drag(name):
    run = run_builtin(name)
    c, veh = run.columns, run.plant_cfg.vehicle
    decel = -np.diff(c["v_mps"]) / run.plant_cfg.period_s
    limit = c["mu_peak_road"][:-1] * veh.g + veh.C_v * c["v_mps"][:-1] ** 2 / veh.M_v
    assert np.all(decel <= limit + 1e-6)


def test_actuator_lag_rate_limit_and_saturation():
    act = BrakeActuator(T_max=1000.0, tau_s=0.01, rate_nm_per_s=50_000.0)
    assert act.saturate(-5.0) == 0.0 and act.saturate(5000.0) == 1000.0
    T, h = 0.0, 1e-4
    for _ in range(100):  # 10 ms with a request of 100 N m: one time constant
        T = act.advance(T, 100.0, h)
    assert T == pytest.approx(100 * (1 - math.exp(-1)), rel=1e-6)
    T = act.advance(0.0, 1000.0, 1e-3)  # lag wants 95 N m in 1 ms; rate allows 50
    assert T == pytest.approx(50.0)


def test_tone_wheel_sensor_measures_constant_speed():
    sensor = WheelSpeedSensor(teeth=48, timer_resolution_s=1e-6)
    plant = Plant(config(sensor=sensor))
    st = plant.initial()
    values = []
    for _ in range(200):
        st, _ = plant.advance(st, 0.0)
        st, m = plant.measure(st)
        values.append(m.omega_w_radps)
        assert m.status == SensorStatus.OK
    w = 25 / 0.3
    # Edge times quantised to 1 us over 1.57 ms tooth periods: about 0.06 % resolution.
    assert np.max(np.abs(np.array(values[5:]) - w)) < 1e-3 * w


def test_tone_wheel_drops_out_at_low_speed():
    sensor = WheelSpeedSensor(teeth=48, min_detect_radps=5.0, dropout_timeout_s=0.02)
    plant = Plant(config(sensor=sensor, v0_mps=1.0))  # 3.3 rad/s: below the sensor's threshold
    st = plant.initial()
    for _ in range(50):
        st, _ = plant.advance(st, 0.0)
    st, m = plant.measure(st)
    assert m.status == SensorStatus.DROPOUT and m.omega_w_radps == 0.0


def test_sensor_noise_comes_from_the_caller():
    plant = Plant(config(sensor=WheelSpeedSensor(noise_std_radps=0.1)))
    st = plant.initial()
    _, a = plant.measure(st, 1.0)
    _, b = plant.measure(st, 1.0)
    fields = ("omega_w_radps", "status", "v_ref_mps", "brake_demand_nm")
    assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields]
    assert a.omega_w_radps == pytest.approx(25 / 0.3 + 0.1)


def test_road_profile_by_time_and_distance():
    road = RoadProfile(0.8, "distance", (RoadSegment(10.0, 20.0, 0.3),))
    assert road.peak_at(100.0, 5.0) == 0.8 and road.peak_at(0.0, 15.0) == 0.3
    assert RoadProfile(0.8, "time", (RoadSegment(1.5, 2.0, 0.5),)).peak_at(1.7, 0.0) == 0.5


def test_substeps_grow_at_low_speed():
    run = run_builtin("paper-fig5")
    c = run.columns
    assert c["substeps"][0] == 1
    assert c["substeps"][-1] > 5
