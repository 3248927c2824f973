"""The plant's sections of a scenario, read and checked into a ``PlantConfig``."""

from __future__ import annotations

import math

from scenarios.common import read_actuator, read_road, read_run, read_sensor, read_tyre, read_vehicle
from scenarios.reader import Document

from .actuator import BrakeActuator
from .plant import Driver, ParameterChange, PlantConfig
from .road import RoadProfile, RoadSegment
from .sensor import WheelSpeedSensor
from .tyre import BurckhardtCurve, PaperCurve


def plant_config(doc: Document) -> PlantConfig:
    """Everything the plant reads: [run], [vehicle], [tyre], [road], [initial], [driver],
    [actuator], [sensor], [[disturbance]]."""
    run = read_run(doc)
    vehicle = read_vehicle(doc)

    tyre = read_tyre(doc)
    if tyre.model == "paper":
        curve: PaperCurve | BurckhardtCurve = PaperCurve(tyre.lambda_p)
    else:
        curve = BurckhardtCurve(*tyre.coeffs)
    road = read_road(doc, tyre)
    segments = tuple(RoadSegment(a, b, mu) for a, b, mu in road.segments)

    init = doc.section("initial")
    v0 = init.quantity("v0", "m/s", positive=True)
    slip0 = init.number("slip0", 0.0, min=-1.0, max=0.0)
    init.done()

    act = read_actuator(doc)
    actuator = BrakeActuator(T_max=act.T_max, tau_s=act.tau_s, rate_nm_per_s=act.rate_nm_per_s, dead_time_s=act.dead_time_s)

    drv = doc.section("driver")
    driver = Driver(
        demand_nm=drv.quantity("brake_demand", "N*m", min=0.0),
        start_s=drv.quantity("start", "s", 0.0, min=0.0),
        ramp_nm_per_s=drv.quantity("ramp", "N*m/s", math.inf, positive=True),
    )
    drv.done()

    sen = read_sensor(doc)
    sensor = WheelSpeedSensor(
        teeth=sen.teeth,
        timer_resolution_s=sen.timer_resolution_s,
        noise_std_radps=sen.noise_std_radps,
        min_detect_radps=sen.min_detect_radps,
        dropout_timeout_s=sen.dropout_timeout_s,
    )
    ref_noise = sen.ref_speed_noise_std_mps

    changes = []
    for d in doc.tables("disturbance"):
        d.choice("parameter", ("b2N",))  # the one parameter the paper varies
        start, end = d.quantity("start", "s", min=0.0), d.quantity("end", "s", min=0.0)
        if end <= start:
            raise d.error("end", "must be after start")
        changes.append(ParameterChange(start, end, d.number("scale", positive=True)))
        d.text("note")
        d.done()

    return PlantConfig(
        vehicle=vehicle,
        curve=curve,
        road=RoadProfile(road.mu_peak, road.by, segments),
        actuator=actuator,
        sensor=sensor,
        driver=driver,
        v0_mps=v0,
        slip0=slip0,
        period_s=run.period_s,
        b2n_changes=tuple(changes),
        ref_speed_noise_std_mps=ref_noise,
    )
