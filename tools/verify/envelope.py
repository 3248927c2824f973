"""The robustness envelope of issue 12, one corner at a time: the plant varied, the ECU's
calibration at nominal, the sliding observer in the loop; per corner and surface whether
the stop completes, the longest lock above 15 km/h and the stop against the limit with drag.

    python -m tools.verify.envelope [SURFACE ...]
"""

from __future__ import annotations

import sys

from scenarios.overrides import load_with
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
}
SURFACES = ("dry", "wet", "snow", "ice")


def corner(surface: str, sets: tuple[str, ...]) -> tuple[bool, float, float]:
    """(stopped, longest lock above 15 km/h [s], stop / limit with drag) of one corner."""
    run = simulate(load_with(surface, ['observer.feedback="sliding"', *NOMINAL, *sets]), quantiser=bus_quantiser())
    c, cfg = run.columns, run.plant_cfg
    veh = cfg.vehicle
    limit = metrics.limit_with_drag_m(cfg.v0_mps, cfg.road.mu_peak, veh.g, veh.C_v, veh.M_v)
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
