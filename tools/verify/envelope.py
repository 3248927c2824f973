"""The robustness envelope of issue 12, one corner at a time: the plant varied, the ECU's
calibration at nominal, the sliding observer in the loop; per corner and surface whether
the stop completes, the longest lock above 15 km/h and the stop against the limit with drag
(for an adhesion jump, the limit of a car at the first road's peak until the jump and the
second's after it).

    python -m tools.verify.envelope [SURFACE ...]

The surfaces are Burckhardt's four and the paper's curve on a 0.8 road at the ends of the
envelope's peak slip, lambda_p 0.06 and 0.30.
"""

from __future__ import annotations

import sys

from scenarios.overrides import load_with
from scenarios.reader import Document
from tools.analysis import metrics
from tools.sim.offline import bus_quantiser, simulate

# The ECU's calibration: the nominal car, an ideal brake and sensor.
NOMINAL = ('ecu.vehicle.M_v="1500 kg"', 'ecu.vehicle.J_w="1.0 kg m^2"', 'ecu.vehicle.r_w="0.3 m"',
           'ecu.actuator.tau="0 ms"', 'ecu.actuator.dead_time="0 ms"')  # fmt: skip
CORNERS: dict[str, tuple[str, ...]] = {
    "nominal": (),
    "mass -20 %": ('vehicle.M_v="1200 kg"',),
    "mass +30 %": ('vehicle.M_v="1950 kg"',),
    "J_w -10 %": ('vehicle.J_w="0.9 kg m^2"',),
    "J_w +10 %": ('vehicle.J_w="1.1 kg m^2"',),
    "r_w -10 %": ('vehicle.r_w="0.27 m"',),
    "r_w +10 %": ('vehicle.r_w="0.33 m"',),
    "lag 20 ms + dead 5 ms": ('actuator.tau="20 ms"', 'actuator.dead_time="5 ms"'),
    "ECU period 10 ms": ('run.period="10 ms"',),
    "noise 0.5 rad/s": ('sensor.noise_std="0.5 rad/s"',),
    "48-tooth wheel": ("sensor.teeth=48",),
    # Adhesion jumps both ways at 1 s, as the sweep's envelope draws them (end time long
    # enough for the rest of the stop at 0.2).
    "jump to 0.2 at 1 s": ('road.segment=[{start = "1 s", end = "1000 s", mu_peak = 0.2}]', 'run.end_time="60 s"'),
    "jump to 0.9 at 1 s": ('road.segment=[{start = "1 s", end = "1000 s", mu_peak = 0.9}]', 'run.end_time="60 s"'),
}
# A surface: the built-in scenario, and the paper's curve in place of its [tyre] (None: its own).
PAPER_ROAD = 0.8
SURFACE_TYRES: dict[str, dict[str, object] | None] = {
    "dry": None, "wet": None, "snow": None, "ice": None,
    "paper 0.06": {"model": "paper", "lambda_p": 0.06}, "paper 0.30": {"model": "paper", "lambda_p": 0.30},
}  # fmt: skip
SURFACES = tuple(SURFACE_TYRES)


def document(surface: str, sets: tuple[str, ...]) -> Document:
    """The corner's scenario: the surface's built-in one (or dry's with the paper's curve on a
    0.8 road), the sliding observer, the ECU at nominal calibration, and ``sets``."""
    tyre = SURFACE_TYRES[surface]
    base = "dry" if tyre is not None else surface
    extra = (f"road.mu_peak={PAPER_ROAD}",) if tyre is not None else ()
    doc = load_with(base, ['observer.feedback="sliding"', *NOMINAL, *extra, *sets])
    if tyre is None:
        return doc
    data = dict(doc.data)
    data["tyre"] = dict(tyre)  # the whole table: the paper's curve has no surface key
    return Document(doc.path, data, doc.overrides)


def corner(surface: str, sets: tuple[str, ...]) -> tuple[bool, float, float]:
    """(stopped, longest lock above 15 km/h [s], stop / limit with drag) of one corner."""
    run = simulate(document(surface, sets), quantiser=bus_quantiser())
    c, cfg = run.columns, run.plant_cfg
    veh = cfg.vehicle
    limit = metrics.limit_on_road_m(cfg.v0_mps, cfg.road, veh.g, veh.C_v / veh.M_v)
    return run.stopped, metrics.max_lock_s(c), metrics.stop_ratio(c, limit)


def main(argv: list[str] | None = None) -> int:
    surfaces = (argv if argv is not None else sys.argv[1:]) or list(SURFACES)
    print("| corner | " + " | ".join(surfaces) + " |")
    print("|---|" + "---|" * len(surfaces))
    for name, sets in CORNERS.items():
        cells = []
        for s in surfaces:
            stopped, lock, ratio = corner(s, sets)
            cells.append(f"{ratio:.3f}{'' if stopped else ' not stopped'}{f', lock {lock:.2f} s' if lock > 0.1 else ''}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
