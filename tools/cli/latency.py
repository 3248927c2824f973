"""``abs-bench latency``: reaction time WheelSpeed -> BrakeCmd and cycle times of a capture.

    abs-bench latency out/run/capture.log --max-p99-us 500 --max-unanswered 0

Prints a compact table, writes ``latency.json`` and ``latency_hist.png`` into ``--out``
(default: the capture's directory) and exits 1 when a threshold given here is broken,
naming each one. See ``tools.analysis.timing`` for what is measured.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tools.analysis.capture_log import load_codec, pair_answers, read_capture
from tools.analysis.timing import Thresholds, format_table, latency_report, write_outputs


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("latency", help="reaction-time and cycle-time statistics of a capture",
                       description="Pair every WheelSpeed with the BrakeCmd answering it, report reaction-time "
                                   "percentiles and the cycle times of the periodic messages; exit 1 when a "
                                   "threshold given is broken.")  # fmt: skip
    p.add_argument("log", type=Path, metavar="LOG", help="capture file (.log, .asc or .blf)")
    p.add_argument("--strict", action="store_true",
                   help="refuse a .log with an unparsable line (default: skip it and report its number)")
    p.add_argument("--out", type=Path, metavar="DIR", help="where latency.json and latency_hist.png go (default: LOG's directory)")
    p.add_argument("--dbc", type=Path, help="DBC with the cycle times (default: the packaged abs_bench.dbc)")
    p.add_argument("--max-p99-us", type=float, metavar="X", help="limit on the reaction-time p99")
    p.add_argument("--max-p999-us", type=float, metavar="X", help="limit on the reaction-time p99.9")
    p.add_argument("--max-unanswered", type=int, metavar="N", help="limit on unanswered WheelSpeed periods")
    p.add_argument("--max-jitter-p99-us", type=float, metavar="X", help="limit on every periodic message's jitter p99")
    p.add_argument("--max-gaps", type=int, metavar="N", help="limit on every periodic message's gaps (> 1.5 periods)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    codec = load_codec(args.dbc)
    cap = read_capture(args.log, codec, strict=args.strict)
    from tools.cli.decode import report_skipped

    report_skipped(cap, "latency")
    thresholds = Thresholds(args.max_p99_us, args.max_p999_us, args.max_unanswered,
                            args.max_jitter_p99_us, args.max_gaps)  # fmt: skip
    pairing = pair_answers(cap)
    report = latency_report(cap, codec.db, thresholds, pairing)
    json_path, png = write_outputs(report, pairing.reaction_us, args.out or args.log.parent)
    print(format_table(report))
    print(f"\nwrote {json_path} and {png}")
    return 0 if report.ok else 1
