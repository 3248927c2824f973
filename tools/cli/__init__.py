"""The ``abs-bench`` command: one subcommand per module in ``tools.cli``.

Each subcommand module defines ``add_parser(subparsers)``, which registers its parser
and sets ``func`` to a callable taking the parsed arguments and returning an exit code
(the shape of cantools' subparsers). User mistakes surface as ``BenchError`` (or a
``ScenarioError``) and are printed here as one line, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from scenarios.reader import ScenarioError
from dbc.bus import BusOpenError
from dbc.secoc import KeyFileError
from tools import native
from tools.errors import BenchError

COMMANDS = ("sim", "report", "run", "verify", "sweep", "decode", "plot", "latency", "bench", "soak", "observability",
            "vcan", "uds", "keygen")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="abs-bench", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"tools.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"tools.cli.{name}":
                continue  # a subcommand not built yet
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    if (rc := native.check()) is not None:  # a stale mypyc build says so, in one line
        return rc
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (BenchError, ScenarioError, KeyFileError, BusOpenError) as exc:
        print(f"abs-bench {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"abs-bench {args.command}: interrupted", file=sys.stderr)
        return 130


