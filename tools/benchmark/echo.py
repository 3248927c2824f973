"""(b) The naive peer: a plain python-can + cantools echo node, as a first attempt would be.

    python -m tools.benchmark.echo --interface remote --channel 127.0.0.1:PORT [--dbc PATH]

``bus.recv()``, ``db.decode_message(id, data)`` with cantools' defaults (choices decoded,
scaling applied) for every frame it knows, and for each WheelSpeed one
``db.encode_message('BrakeCmd', {...})`` with the defaults (strict range checks), the
decoded seq and brake demand passed back, and ``bus.send``. No E2E (the CRC byte is 0),
no state: the reference our ECU's shell is measured against. It imports python-can and
cantools only (not this project's codec), so its cost is the libraries'.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any, Callable

import can
import cantools

DEFAULT_DBC = Path(__file__).resolve().parents[2] / "dbc" / "abs_bench.dbc"


class NaiveEcho:
    """Answers each WheelSpeed with one BrakeCmd of the same seq, the library way."""

    def __init__(self, bus: can.BusABC, db: cantools.database.Database) -> None:
        self.bus, self.db = bus, db
        self.request_id = db.get_message_by_name("WheelSpeed").frame_id
        self.answer_id = db.get_message_by_name("BrakeCmd").frame_id
        self.counter = 0
        self.answered = 0
        self.stop_requested = False

    def handle(self, msg: can.Message) -> None:
        """One received frame."""
        try:
            signals = self.db.decode_message(msg.arbitration_id, msg.data)
        except (KeyError, ValueError, cantools.database.DecodeError):
            return  # not in the DBC, or a wrong length: a naive node ignores it
        if msg.arbitration_id == self.request_id:
            data = self.db.encode_message("BrakeCmd", {
                "BrakeCmd_CRC": 0,
                "BrakeCmd_Counter": self.counter,
                "EcuMode": "ABS_ACTIVE",
                "BrakeCmd_Seq": signals["WheelSpeed_Seq"],
                "BrakeTorqueReq": signals["BrakeDemand"],
                "EcuFaultFlags": 0,
                "BrakeCmd_Freshness": 0,  # SecOC left out: a naive node
                "BrakeCmd_MAC": 0,
            })  # fmt: skip
            self.bus.send(can.Message(arbitration_id=self.answer_id, data=data, is_extended_id=False, is_fd=len(data) > 8))
            self.counter = (self.counter + 1) % 16
            self.answered += 1
        elif signals.get("BenchCommand") == "STOP":
            self.stop_requested = True

    def run(self, until: Callable[[], bool] = lambda: False, timeout_s: float = 0.5) -> None:
        """Handle frames until BenchControl STOP, SIGTERM or ``until()``."""
        while not (self.stop_requested or until()):
            msg = self.bus.recv(timeout_s)
            if msg is not None:
                self.handle(msg)


def argv(python: str, interface: str, channel: str, dbc_path: Path = DEFAULT_DBC) -> list[str]:
    """The command line that starts this peer."""
    return [python, "-m", "tools.benchmark.echo", "--interface", interface, "--channel", channel, "--dbc", str(dbc_path)]


def main(args: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.benchmark.echo", description=__doc__.splitlines()[0])
    p.add_argument("--interface", required=True, help="python-can interface (socketcan, remote, ...)")
    p.add_argument("--channel", required=True, help="vcan0, or HOST:PORT of the hub")
    p.add_argument("--dbc", type=Path, default=DEFAULT_DBC, help="the DBC (default: the packaged abs_bench.dbc)")
    a = p.parse_args(args)
    db = cantools.database.load_file(str(a.dbc))
    # The control frames are CAN FD: on socketcan a node must ask for them (python-can's fd=True).
    bus = can.Bus(interface=a.interface, channel=a.channel, **({"fd": True} if a.interface == "socketcan" else {}))
    node = NaiveEcho(bus, db)

    def stop(signum: int, frame: Any) -> None:
        node.stop_requested = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(f"naive-echo: ready on {bus.channel_info}", flush=True)
    try:
        node.run()
    finally:
        bus.shutdown()
    print(f"naive-echo: {node.answered} answered", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
