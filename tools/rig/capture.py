"""Recording every frame of a run with python-can's own writers.

A separate bus connection (its own socket, as candump has) feeds a ``can.Notifier``
into ``can.Logger``; it also receives what the bench itself sends on it (BenchControl),
so the capture holds every frame of the run. ``can.Logger`` which picks the format by suffix: candump ``.log`` (default),
``.asc`` or ``.blf``. Stopping flushes and closes the file, so a run interrupted by
Ctrl-C or SIGTERM still leaves a complete, readable capture.

On socketcan the capture's socket gets a large receive buffer: the writer is Python and
the nodes write to the raw socket, so in a lockstep run (or inside the slow QEMU guest)
the capture may fall behind for a while, and a CAN_RAW socket's default buffer holds
about 278 frames before the kernel drops the next ones.
"""

from __future__ import annotations

import socket
from pathlib import Path

import can

from dbc.bus import open_bus

FORMATS = (".log", ".asc", ".blf")
RECEIVE_BUFFER_BYTES = 16 << 20  # about 16,000 frames of backlog on vcan
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # Linux; past net.core.rmem_max, needs CAP_NET_ADMIN


def widen_receive_buffer(bus: can.BusABC, size: int = RECEIVE_BUFFER_BYTES) -> int | None:
    """Ask for ``size`` bytes of receive buffer on a socketcan bus's socket (forced past
    the system's maximum where allowed); the size granted, None for other interfaces."""
    sock = getattr(bus, "socket", None)
    if not isinstance(sock, socket.socket):
        return None
    for option in (SO_RCVBUFFORCE, socket.SO_RCVBUF):
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, size)
            break
        except OSError:  # no CAP_NET_ADMIN: the plain option, capped at rmem_max
            continue
    return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))


class Capture:
    """Records everything on the bus into ``path`` from ``start`` to ``stop``."""

    def __init__(self, path: Path, bus_kwargs: dict[str, object]):
        if path.suffix not in FORMATS:
            raise ValueError(f"capture format {path.suffix!r}: not one of {', '.join(FORMATS)}")
        self.path = path
        kw = dict(bus_kwargs)
        interface, channel = kw.pop("interface", None), kw.pop("channel", None)
        self.bus = open_bus(interface, channel, receive_own_messages=True, **kw)  # one line if it cannot
        self.receive_buffer_bytes = widen_receive_buffer(self.bus)
        self.writer = can.Logger(str(path))
        self.notifier = can.Notifier(self.bus, [self.writer], timeout=0.05)
        self._stopped = False

    def stop(self) -> None:
        """Stop receiving, flush and close the file; safe to call twice."""
        if self._stopped:
            return
        self._stopped = True
        self.notifier.stop(timeout=2.0)  # also stops (flushes and closes) the writer
        self.bus.shutdown()

    def __enter__(self) -> "Capture":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
