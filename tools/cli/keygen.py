"""``abs-bench keygen FILE``: a new SecOC key (AES-128) for the nodes, never from the repository."""

from __future__ import annotations

import argparse
from pathlib import Path

import dbc
from tools.errors import BenchError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("keygen", help="make a SecOC key file for the nodes (--key-file)",
                       description="Write a new random AES-128 key (hex, mode 0600) for the SecOC authentication "
                                   "of BrakeCmd, WheelSpeed, VehicleSpeedRef and BenchControl. Give the same file "
                                   "to abs-ecu, abs-plant and abs-bench run with --key-file.")  # fmt: skip
    p.add_argument("file", type=Path, help="the key file to create (refused if it exists)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        dbc.keygen(args.file)
    except dbc.KeyFileError as exc:
        raise BenchError(str(exc)) from None
    print(f"abs-bench keygen: wrote a new key to {args.file}")
    return 0
