"""``abs-plant``: the plant emulator node as a process on a ``can.BusABC``.

Arguments, the bus, signals, one-line errors around ``plant_emulator.shell.PlantShell``
(the timing modes and the soak) and ``plant_emulator.bus_node.PlantNode`` (what the node
does per period). Kept apart from them so that they can be compiled (``make native``)
while ``python -m plant_emulator.node`` still runs this file.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

import can

import dbc
from scenarios.common import read_run
from scenarios.faults import parse_fault, read_faults
from scenarios.overrides import add_set_argument, load_with
from scenarios.reader import ScenarioError

from .bus_node import PlantNode
from .config import plant_config
from .shell import PlantShell

def build_parser(prog: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    p.add_argument("--scenario", required=True, help="a built-in scenario name or a path")
    p.add_argument("--interface", help="python-can interface (socketcan, remote, virtual, ...); default: python-can's config")
    p.add_argument("--channel", help="channel (vcan0, 127.0.0.1:PORT, ...); default: python-can's config")
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor-noise stream")
    p.add_argument("--record", type=Path, help="append the per-period ground truth here (raw .f64 + .json header)")
    p.add_argument("--wait-start", action="store_true", help="wait for BenchControl START before the first period")
    p.add_argument("--start-timeout", type=float, default=30.0, help="seconds to wait for START")
    p.add_argument("--fault", action="append", default=[], metavar="KIND@START[+DURATION][:ARG]",
                   help="inject a fault into the frames this node sends (repeatable; also [[faults]] in the scenario)")
    p.add_argument("--key-file", type=Path, required=True, help="the SecOC key shared by the nodes ('abs-bench keygen FILE')")
    p.add_argument("--soak", type=float, metavar="SECONDS", help="repeat the stop until this much wall time has passed")
    p.add_argument("--cmd-timeout", type=float, default=1.0,
                   help="lockstep: seconds to wait for each BrakeCmd before counting it lost (long: a loss changes the result)")
    add_set_argument(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser("abs-plant").parse_args(argv)
    try:
        doc = load_with(args.scenario, args.sets)
        cfg = plant_config(doc)
        run = read_run(doc)
        faults = read_faults(doc, run.period_s) + tuple(parse_fault(f, run.period_s) for f in args.fault)
        secoc = dbc.SecOC.from_file(args.key_file)
    except (ScenarioError, dbc.KeyFileError) as exc:
        print(f"abs-plant: error: {exc}", file=sys.stderr)
        return 2
    try:
        bus = dbc.open_bus(args.interface, args.channel)
    except dbc.BusOpenError as exc:
        print(f"abs-plant: error: {exc}", file=sys.stderr)
        return 2
    node = PlantNode(cfg, end_time_s=run.end_time_s, stop_speed_mps=run.stop_speed_mps,
                     lockstep=args.mode == "lockstep", seed=args.seed, faults=faults, secoc=secoc)  # fmt: skip
    shell = PlantShell(node, bus, cmd_timeout_s=args.cmd_timeout)

    def stop(signum: int, frame: Any) -> None:
        node.stop_requested = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    if args.record:
        shell.record_to(args.record)
    dbc.settle_heap()  # no full collection of the start-up's objects mid-loop
    print(f"abs-plant: ready on {bus.channel_info} ({args.mode})", flush=True)
    status = 0
    try:
        if args.wait_start and not shell.wait_start(args.start_timeout):
            print("abs-plant: no START from the bench; stopping", file=sys.stderr)
            return 3
        c = shell.run(args.mode == "realtime", args.soak)
        ids = ", ".join(f"{i} {'+'.join(kinds)}" for i, kinds in node.ids.report().items()) or "none"
        print(f"abs-plant: {c.periods} periods, {c.lost} commands lost, {c.late} late, {c.stale} stale refused, "
              f"{c.rejected} rejected, {c.unknown_ids} unknown IDs, {c.late_periods} late periods, intrusion: {ids}",
              flush=True)  # fmt: skip
        for entry in node.bench_log.entries:
            print(f"abs-plant: BenchControl {entry['command']} (reason {entry['reason']}, seq {entry['seq']}): "
                  f"{entry['verdict'].lower()}", flush=True)  # fmt: skip
        if node.bench_log.unexpected_end():
            print(f"abs-plant: {node.bench_log.line()}", file=sys.stderr)
            status = 4
    except can.CanError as exc:
        print(f"abs-plant: error: bus failed: {exc}", file=sys.stderr)
        status = 1
    finally:
        shell.close_record()
        bus.shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
