"""(a) The floor: the transport's own round trip, answered by a responder that does nothing.

    python -m tools.benchmark.floor --interface socketcan --channel vcan0
    python -m tools.benchmark.floor --interface remote --channel 127.0.0.1:PORT

On socketcan the responder is a raw ``AF_CAN`` socket from the standard library (no
python-can): it receives every frame and sends each WheelSpeed back unchanged
under BrakeCmd's identifier (both given on the command line, from the DBC). On the remote hub it is a python-can remote client that does the same with
the received ``can.Message`` itself (no decode, no new message). It receives the
VehicleSpeedRef frames too, as the other peers do, and only echoes WheelSpeed.

Only the standard library is imported at the top (python-can only for the remote one):
inside the QEMU guest every import costs seconds, and this module runs there as a process.
"""

from __future__ import annotations

import argparse
import signal
import struct
import sys
from typing import Any

# struct canfd_frame: id, len, flags, 2 reserved, data[64]; a classic struct can_frame is its first 16 bytes
CANFD_FRAME = struct.Struct("=IBB2x64s")


def serve_raw(channel: str, request_id: int, answer_id: int) -> None:
    """Echo WheelSpeed on a raw AF_CAN socket until SIGTERM."""
    import socket

    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FD_FRAMES, 1)  # the control frames are CAN FD
    s.bind((channel,))
    print(f"floor: ready on {channel} (raw AF_CAN socket)", flush=True)
    recv, send = s.recv, s.send
    while True:
        buf = recv(CANFD_FRAME.size)
        if struct.unpack_from("=I", buf)[0] == request_id:  # the same bytes back (can_frame or canfd_frame)
            send(struct.pack("=I", answer_id) + buf[4:])


def serve_remote(channel: str, request_id: int, answer_id: int) -> None:
    """Echo WheelSpeed as a python-can remote client until SIGTERM."""
    import can

    bus = can.Bus(interface="remote", channel=channel)
    print(f"floor: ready on {bus.channel_info} (python-can remote client, raw)", flush=True)
    recv, send = bus.recv, bus.send
    try:
        while True:
            m = recv(1.0)
            if m is not None and m.arbitration_id == request_id:
                m.arbitration_id = answer_id
                send(m)
    finally:
        bus.shutdown()


def argv(python: str, interface: str, channel: str) -> list[str]:
    """The command line that starts this responder: WheelSpeed answered under BrakeCmd's ID."""
    import dbc

    ids = [str(dbc.frame_id(dbc.WheelSpeed)), str(dbc.frame_id(dbc.BrakeCmd))]
    return [python, "-m", "tools.benchmark.floor", "--interface", interface, "--channel", channel, "--ids", *ids]


def main(args: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.benchmark.floor", description=__doc__.splitlines()[0])
    p.add_argument("--interface", choices=("socketcan", "remote"), required=True)
    p.add_argument("--channel", required=True, help="vcan0, or HOST:PORT of the hub")
    p.add_argument("--ids", nargs=2, type=int, required=True, metavar=("REQUEST", "ANSWER"),
                   help="the identifier to answer and the one to answer under")
    a = p.parse_args(args)

    def stop(signum: int, frame: Any) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    (serve_raw if a.interface == "socketcan" else serve_remote)(a.channel, *a.ids)
    return 0


if __name__ == "__main__":
    sys.exit(main())
