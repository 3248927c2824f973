"""The plant's sections of a scenario, read and checked into a ``PlantConfig``."""

from __future__ import annotations

import math

from scenarios.common import read_run, read_vehicle
from scenarios.reader import Document

from .actuator import BrakeActuator
from .plant import Driver, ParameterChange, PlantConfig
from .road import RoadProfile, RoadSegment
from .sensor import WheelSpeedSensor
from .tyre import BURCKHARDT_SURFACES, BurckhardtCurve, PaperCurve


def plant_config(doc: Document) -> PlantConfig:
    """Everything the plant reads: [run], [vehicle], [tyre], [road], [initial], [driver],
    [actuator], [sensor], [[disturbance]]."""
    run = read_run(doc)
    vehicle = read_vehicle(doc)

    tyre = doc.section("tyre")
    model = tyre.choice("model", ("paper", "burckhardt"))
    if model == "paper":
        curve: PaperCurve | BurckhardtCurve = PaperCurve(tyre.number("lambda_p", min=0.01, max=1.0))
    else:
        surface = tyre.choice("surface", (*BURCKHARDT_SURFACES, "custom"))
        if surface == "custom":
            curve = BurckhardtCurve(tyre.number("c1", positive=True), tyre.number("c2", positive=True), tyre.number("c3", min=0.0))
        else:
            curve = BURCKHARDT_SURFACES[surface]
    tyre.done()

    road = doc.section("road")
    by = road.choice("by", ("time", "distance"), "time")
    unit = "s" if by == "time" else "m"
    default_peak = curve.natural_peak if isinstance(curve, BurckhardtCurve) else None
    base = road.number("mu_peak", default_peak, positive=True, max=2.0)
    segments = []
    for seg in road.subtables("segment"):
        start = seg.quantity("start", unit, min=0.0)
        end = seg.quantity("end", unit, min=0.0)
        if end <= start:
            raise seg.error("end", f"must be after start ({start:g} {unit})")
        segments.append(RoadSegment(start, end, seg.number("mu_peak", positive=True, max=2.0)))
        seg.done()
    road.done()

    init = doc.section("initial")
    v0 = init.quantity("v0", "m/s", positive=True)
    slip0 = init.number("slip0", 0.0, min=-1.0, max=0.0)
    init.done()

    act = doc.section("actuator")
    actuator = BrakeActuator(
        T_max=act.quantity("T_max", "N*m", positive=True),
        tau_s=act.quantity("tau", "s", 0.0, min=0.0),
        rate_nm_per_s=act.quantity("rate_limit", "N*m/s", math.inf, positive=True),
    )
    act.done()

    drv = doc.section("driver")
    driver = Driver(
        demand_nm=drv.quantity("brake_demand", "N*m", min=0.0),
        start_s=drv.quantity("start", "s", 0.0, min=0.0),
        ramp_nm_per_s=drv.quantity("ramp", "N*m/s", math.inf, positive=True),
    )
    drv.done()

    sen = doc.section("sensor")
    sensor = WheelSpeedSensor(
        teeth=sen.integer("teeth", 0, min=0, max=1000),
        timer_resolution_s=sen.quantity("timer_resolution", "s", 1e-6, positive=True),
        noise_std_radps=sen.quantity("noise_std", "rad/s", 0.0, min=0.0),
        min_detect_radps=sen.quantity("min_detect_speed", "rad/s", 0.0, min=0.0),
        dropout_timeout_s=sen.quantity("dropout_timeout", "s", 0.05, positive=True),
    )
    ref_noise = sen.quantity("ref_speed_noise_std", "m/s", 0.0, min=0.0)
    sen.done()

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
        road=RoadProfile(base, by, tuple(segments)),
        actuator=actuator,
        sensor=sensor,
        driver=driver,
        v0_mps=v0,
        slip0=slip0,
        period_s=run.period_s,
        b2n_changes=tuple(changes),
        ref_speed_noise_std_mps=ref_noise,
    )
