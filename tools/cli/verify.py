"""``abs-bench verify``: the regulation-style test catalogue, with verdicts."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ecu.controller import CONTROLLERS
from scenarios.overrides import add_set_argument


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("verify", help="run the test catalogue (R13-H Annex 6, FMVSS 135 style) with verdicts",
                       description="Run the catalogue's tests for each controller: by default over the bus in lockstep "
                                   "(the two nodes exchanging CAN frames in this process); --offline on the cores; "
                                   "--processes as node processes on the hub or vcan0. Writes DIR/verify.json and "
                                   "DIR/verify.md; exit status 1 when a test fails.")  # fmt: skip
    p.add_argument("--controller", action="append", choices=CONTROLLERS, metavar="NAME",
                   help=f"a controller to verify (repeatable; {', '.join(CONTROLLERS)}); default: smc")  # fmt: skip
    how = p.add_mutually_exclusive_group()
    how.add_argument("--offline", action="store_true", help="run the cores in one loop, no bus")
    how.add_argument("--processes", action="store_true",
                     help="run abs-ecu and abs-plant as processes on the bus (vcan0, else the hub), lockstep")  # fmt: skip
    p.add_argument("--interface", choices=("socketcan", "remote"), help="with --processes: the transport (default: vcan0 if up)")
    p.add_argument("--test", action="append", metavar="NAME", help="run only this test (repeatable)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    add_set_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from scenarios.overrides import parse_override
    from tools.errors import BenchError
    from tools.verify.catalogue import catalogue
    from tools.verify.runner import markdown, run_catalogue, write

    for s in args.sets:
        parse_override(s)  # a malformed --set fails before any run
    names = {t.name for t in catalogue()}
    for name in args.test or ():
        if name not in names:
            raise BenchError(f"--test {name}: no such test (tests: {', '.join(sorted(names))})")
    controllers = list(dict.fromkeys(args.controller or ["smc"]))
    mode = "offline" if args.offline else "bus" if args.processes else "lockstep"
    transport = None
    if mode == "bus":
        from tools.rig.transport import choose

        transport = choose(args.interface, None)
        print(f"abs-bench verify: {transport.reason}", flush=True)

    def progress(r) -> None:  # type: ignore[no-untyped-def]
        v = r.verdict
        print(f"  {r.test.name:28s} {r.controller:10s} {v.value:9.3f} {v.unit:8s} {'pass' if v.passed else 'FAIL'}", flush=True)

    results = run_catalogue(controllers, mode, args.sets, args.out, transport, args.test, progress)
    doc = write(args.out, results, mode, args.sets)
    print(markdown(results))
    print(json.dumps({"passed": doc["passed"], "failed": [f"{t['name']} ({t['controller']})" for t in doc["tests"] if not t["passed"]]}))
    print(f"results in {args.out}/ (verify.json, verify.md)")
    return 0 if doc["passed"] else 1
