"""``abs-bench run``: the bench over a bus, ECU and plant emulator as separate processes."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from scenarios.faults import KINDS, parse_fault
from scenarios.overrides import add_set_argument, load_with
from scenarios.reader import builtin_names

from tools.rig.transport import choose


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a scenario on the CAN bench (plant and ECU processes)",
                       description="Start the hub if needed, the ECU and the plant as processes, record every "
                                   "frame, and write trace.csv, params.json, summary.json, figure.png and the "
                                   "capture into --out.")  # fmt: skip
    p.add_argument("--scenario", required=True, help=f"a built-in name ({', '.join(builtin_names())}) or a path")
    p.add_argument("--interface", choices=("socketcan", "remote", "virtual"),
                   help="default: socketcan on vcan0 when present, else the remote hub")  # fmt: skip
    p.add_argument("--channel", help="vcan0 for socketcan; HOST:PORT of a running hub for remote (default: start one)")
    p.add_argument("--mode", choices=("realtime", "lockstep"),
                   help="default: realtime on socketcan; lockstep on the remote hub, whose round trip "
                        "(p99 above 1 ms here) cannot hold a 1 ms period")  # fmt: skip
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--format", choices=(".log", ".asc", ".blf"), default=".log", help="capture format (candump .log by default)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor-noise stream")
    p.add_argument("--cmd-timeout", type=float, default=1.0, help="lockstep: seconds the plant waits for each BrakeCmd")
    p.add_argument("--key-file", type=Path, help="the SecOC key of the nodes ('abs-bench keygen FILE'); "
                                                 "default: a fresh key for this run in OUT/bench.key")
    p.add_argument("--fault", action="append", default=[], metavar="KIND@START[+DURATION][:ARG]",
                   help="inject a fault (repeatable; also [[faults]] in the scenario); kinds: " + ", ".join(KINDS))
    add_set_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tools.rig.session import run_bench  # heavy imports (matplotlib) only when run

    from scenarios.common import read_run

    doc = load_with(args.scenario, args.sets)
    period = read_run(doc).period_s
    faults = tuple(parse_fault(f, period) for f in args.fault)
    transport = choose(args.interface, args.channel)
    if transport.interface == "virtual":
        from tools.errors import BenchError

        raise BenchError("interface virtual works in one process only; abs-bench run starts processes (use remote)")
    mode = args.mode or ("realtime" if transport.interface == "socketcan" else "lockstep")
    print(f"abs-bench run: {transport.reason}; mode {mode}{'' if args.mode else ' (default for this transport)'}", flush=True)
    result = run_bench(doc, transport, mode=mode, out=args.out, capture_format=args.format, seed=args.seed,
                       cmd_timeout_s=args.cmd_timeout, faults=faults, sets=tuple(args.sets),
                       key_file=args.key_file)  # fmt: skip
    print(json.dumps(result.summary, indent=2))
    for note in result.notes:
        print(f"abs-bench run: {note}")
    print(f"results in {args.out}/ (trace.csv, params.json, summary.json, figure.png, capture{args.format})")
    if result.interrupted:
        print("abs-bench run: interrupted", flush=True)
        return 130
    return 1 if result.failed else 0
