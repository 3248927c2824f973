"""``abs-ecu``: the ABS ECU node as a process on a ``can.BusABC``.

Arguments, the bus, signals, one-line errors around ``ecu.shell.EcuShell`` (the I/O
loop) and ``ecu.bus_node.EcuNode`` (what the node does per frame), and the diagnostic task
beside them (``ecu.diag_task.DiagProcess``, forked before the loop opens its bus: the UDS
server in a process the loop preempts). Kept apart from them so that they can be compiled
(``make native``) while ``python -m ecu.node`` still runs this file.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

import can

import dbc
from scenarios.overrides import add_set_argument, load_with
from scenarios.reader import ScenarioError

from .bus_node import EcuNode
from .config import ecu_config
from .controller import CONTROLLERS
from .diag_board import DiagBoard
from .diag_task import DIAG_IDS, DiagProcess
from .shell import EcuShell

def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="abs-ecu", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", required=True, help="a built-in scenario name or a path")
    p.add_argument("--interface", help="python-can interface; default: python-can's config (CAN_INTERFACE, config file)")
    p.add_argument("--channel", help="channel; default: python-can's config (CAN_CHANNEL, config file)")
    p.add_argument("--record", type=Path, help="append what the ECU computes each period here (raw .f64 + .json header)")
    p.add_argument("--max-idle", type=float, help="exit after this many seconds without any frame")
    auth = p.add_mutually_exclusive_group(required=True)
    auth.add_argument("--key-file", type=Path, help="the SecOC key shared by the nodes ('abs-bench keygen FILE')")
    auth.add_argument("--no-auth", action="store_true",
                      help="no SecOC: accept unauthenticated frames (only the benchmark's baseline; never on a shared bus)")
    p.add_argument("--mode", choices=("realtime", "lockstep"),
                   help="timing mode, fixed from the start (default: the first BenchControl START's, else realtime)")
    p.add_argument("--controller", choices=CONTROLLERS,
                   help="the controller to run (default: the scenario's [controller] kind, else smc)")  # fmt: skip
    add_set_argument(p)
    args = p.parse_args(argv)
    try:
        sets = [*args.sets, *([f'controller.kind="{args.controller}"'] if args.controller else [])]
        cfg = ecu_config(load_with(args.scenario, sets))
        secoc = None if args.no_auth else dbc.SecOC.from_file(args.key_file)
    except (ScenarioError, dbc.KeyFileError) as exc:
        print(f"abs-ecu: error: {exc}", file=sys.stderr)
        return 2
    board = DiagBoard()
    diag = DiagProcess(cfg, board, args.interface, args.channel)
    try:
        diag.start()
        bus = dbc.open_bus(args.interface, args.channel, refuse=DIAG_IDS)  # the diagnostic task's frames
    except dbc.BusOpenError as exc:
        diag.stop()
        print(f"abs-ecu: error: {exc}", file=sys.stderr)
        return 2
    mode = None if args.mode is None else dbc.BenchMode[args.mode.upper()]
    node = EcuNode(cfg, secoc=secoc, mode=mode)
    shell = EcuShell(node, bus, board)
    if args.record:
        shell.record_to(args.record)

    def stop(signum: int, frame: Any) -> None:
        node.stop_requested = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    dbc.settle_heap()  # no full collection of the start-up's objects mid-loop
    print(f"abs-ecu: ready on {bus.channel_info} ({cfg.controller} controller, {cfg.feedback} feedback; "
          f"diagnostics: {diag.description})", flush=True)  # fmt: skip
    status = 0
    try:
        shell.run(args.max_idle)
    except can.CanError as exc:
        print(f"abs-ecu: error: bus failed: {exc}", file=sys.stderr)
        status = 1
    finally:
        shell.close_record()
        bus.shutdown()
        diag.stop()
    rej = ", ".join(f"{k} {v}" for k, v in sorted(node.rejections.items())) or "none"
    ids = ", ".join(f"{i} {'+'.join(kinds)}" for i, kinds in node.ids.report().items()) or "none"
    print(f"abs-ecu: {node.handled} periods handled, rejected: {rej}, timeouts {node.timeouts}, "
          f"{node.late_periods} late periods, {node.stale_dropped} stale dropped, intrusion: {ids}", flush=True)  # fmt: skip
    for entry in node.bench_log.entries:
        print(f"abs-ecu: BenchControl {entry['command']} (reason {entry['reason']}, seq {entry['seq']}): "
              f"{entry['verdict'].lower()}", flush=True)  # fmt: skip
    if status == 0 and node.bench_log.unexpected_end():
        print(f"abs-ecu: {node.bench_log.line()}", file=sys.stderr)
        status = 4
    return status


if __name__ == "__main__":
    sys.exit(main())
