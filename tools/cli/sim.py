"""``abs-bench sim``: run a scenario offline (no bus) and write its results."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from scenarios.overrides import add_set_argument, load_with
from scenarios.reader import builtin_names



def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="run a scenario offline, without a bus",
                       description="Run plant and ECU cores in one process and write trace.csv, params.json, "
                                   "summary.json and figure.png.")  # fmt: skip
    p.add_argument("--scenario", required=True, help=f"a built-in name ({', '.join(builtin_names())}) or a path")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor-noise stream")
    p.add_argument("--no-bus-scaling", action="store_true",
                   help="feed the ECU unquantised values (default: round them as the DBC signals do)")  # fmt: skip
    add_set_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tools.sim.offline import bus_quantiser, simulate  # heavy imports (matplotlib) only when run
    from tools.analysis.results import write_results

    doc = load_with(args.scenario, args.sets)
    result = simulate(doc, quantiser=None if args.no_bus_scaling else bus_quantiser(), seed=args.seed)
    summary = write_results(args.out, doc.name, result.columns, result.plant_cfg, result.ecu_cfg, result.stopped)
    print(json.dumps(summary, indent=2))
    print(f"results in {args.out}/ (trace.csv, params.json, summary.json, figure.png)")
    return 0
