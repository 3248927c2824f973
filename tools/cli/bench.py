"""``abs-bench bench``: the bench's timing, measured side by side in one run.

    abs-bench bench --out out/bench                 # socketcan on vcan0 if present, else the hub
    abs-bench bench --out out/bench --vm            # the same inside the QEMU guest (vcan0)
    abs-bench bench --out out/bench --frames 500    # fewer periods per peer
    abs-bench bench --out out/bench-uds --stages reaction,uds   # some stages only

Prints a markdown table and writes ``DIR/bench.json`` (see ``tools.benchmark``). Exits 0
when every measurement ran, 1 when one failed, and with ``--strict`` also 1 when a target
is missed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tools.errors import BenchError
from tools.rig.transport import choose

GUEST_TIMEOUT_S = 900.0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure the transport's floor, a naive echo, the ECU, jitter, lockstep speed",
                       description="Measure, side by side in one run: the transport's raw round trip, a naive "
                                   "python-can + cantools echo and abs-ecu (reaction-time percentiles), the plant's "
                                   "1 ms cycle jitter (and cangen's where vcan exists), lockstep speed per "
                                   "transport and the ECU step's CPU time; print a markdown table and write "
                                   "DIR/bench.json.")  # fmt: skip
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--vm", action="store_true", help="run the whole bench inside the QEMU guest (real SocketCAN, vcan0)")
    p.add_argument("--interface", choices=("socketcan", "remote"),
                   help="default: socketcan on vcan0 when present, else the remote hub")  # fmt: skip
    p.add_argument("--frames", type=int, metavar="N",
                   help="periods driven per peer (default 3000; 500 inside the QEMU guest)")  # fmt: skip
    p.add_argument("--stages", metavar="LIST", help="comma-separated stages to run (default: all of "
                   "reaction, profile, uds, jitter, lockstep, step_cost)")  # fmt: skip
    p.add_argument("--strict", action="store_true", help="exit 1 when a target is missed")
    p.add_argument("--vm-timeout", type=float, default=GUEST_TIMEOUT_S, metavar="S",
                   help=f"with --vm: kill the guest after S seconds (default {GUEST_TIMEOUT_S:g})")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.frames is not None and args.frames < 1:
        raise BenchError(f"--frames must be at least 1, not {args.frames}")
    if args.vm:
        return _in_guest(args)
    from tools.benchmark import machine, suite, table  # heavy imports only when run

    stages = suite.STAGES if not args.stages else tuple(s.strip() for s in args.stages.split(","))
    unknown = [s for s in stages if s not in suite.STAGES]
    if unknown:
        raise BenchError(f"--stages: {', '.join(unknown)} not among {', '.join(suite.STAGES)}")
    transport = choose(args.interface, None)
    print(f"abs-bench bench: {transport.reason}", flush=True)
    sizes = suite.Sizes.default(machine.in_guest(), args.frames)
    doc = table.finish(suite.run(args.out, transport, sizes=sizes, stages=stages, log=lambda s: print(s, flush=True)))
    path = table.write(doc, args.out)
    print()
    print(table.table(doc))
    print(f"\nwrote {path}")
    if doc["errors"]:
        return 1
    return 1 if args.strict and any(t["pass"] is False for t in doc["targets"]) else 0


def _in_guest(args: argparse.Namespace) -> int:
    from tools import vcan_vm

    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "tools.cli", "bench", "--out", str(out)]
    if args.frames is not None:
        argv += ["--frames", str(args.frames)]
    if args.interface:
        argv += ["--interface", args.interface]
    if args.strict:
        argv.append("--strict")
    if args.stages:
        argv += ["--stages", args.stages]
    print(f"abs-bench bench: running inside the QEMU guest: {' '.join(argv[1:])}", flush=True)
    repo = Path(__file__).resolve().parents[2]
    return vcan_vm.run_in_guest(argv, timeout_s=args.vm_timeout, cwd=str(repo))
