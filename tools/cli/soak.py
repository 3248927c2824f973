"""``abs-bench soak``: real time at 1 ms for minutes, stop after stop (not run in CI)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from scenarios.reader import load

from tools.rig.transport import choose


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("soak", help="a long real-time run: missing frames, late periods, memory growth")
    p.add_argument("--scenario", default="paper-fig5", help="the stop to repeat (default paper-fig5)")
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--interface", choices=("socketcan", "remote"))
    p.add_argument("--channel")
    p.add_argument("--out", type=Path, default=Path("out/soak"))
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tools.rig.endurance import soak

    transport = choose(args.interface, args.channel)
    print(f"abs-bench soak: {transport.reason}; {args.minutes:g} min of real time", flush=True)
    result = soak(load(args.scenario), transport, seconds=args.minutes * 60.0, out=args.out)
    print(json.dumps(result, indent=2))
    growth = [g for g in result["rss_growth"].values() if g is not None]
    ok = result["frames_missing_from_capture"] == 0 and all(abs(g) <= 0.05 for g in growth)
    print(f"abs-bench soak: {'PASS' if ok else 'FAIL'}: {result['frames_missing_from_capture']} frames missing from "
          f"the capture, resident memory growth {', '.join(f'{g:+.1%}' for g in growth)}")  # fmt: skip
    return 0 if ok else 1
