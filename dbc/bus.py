"""Opening a python-can bus for a node, with python-can's own configuration as default,
and the node process's heap made ready for its loop."""

from __future__ import annotations

import gc

import can


class BusOpenError(Exception):
    """The bus could not be opened; the message is one line naming interface and channel."""


def open_bus(interface: str | None = None, channel: str | None = None, **kwargs: object) -> can.BusABC:
    """``can.Bus`` with the given interface and channel; what is not given comes from
    python-can's configuration (CAN_INTERFACE, CAN_CHANNEL, its config file). On socketcan
    the socket takes CAN FD frames (the SecOC-secured control messages are FD)."""
    if interface == "socketcan":
        kwargs.setdefault("fd", True)
    args: dict[str, object] = {k: v for k, v in (("interface", interface), ("channel", channel)) if v}
    try:
        return can.Bus(**args, **kwargs)  # type: ignore[arg-type]  # python-can's own keywords, checked there
    except Exception as exc:  # python-can raises OSError, CanError, ValueError, ImportError... here
        where = f"{interface or '(python-can config)'} {channel or ''}".strip()
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BusOpenError(f"cannot open the bus {where}: {detail}") from None
    except BaseException as exc:  # e.g. the remote client's websocket errors are not all Exceptions
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        where = f"{interface or '(python-can config)'} {channel or ''}".strip()
        raise BusOpenError(f"cannot open the bus {where}: {type(exc).__name__}") from None


def settle_heap() -> None:
    """Move everything the node has built so far (the imports, the DBC, the configuration,
    the socket: about 43,000 objects) out of the garbage collector's reach, just before its
    loop (``gc.freeze``, the pattern of forking servers). A full collection would walk them
    all: 16-33 ms on this 2 vCPU host, 12-30x that in the TCG guest, several periods of the
    loop in which no frame is read or sent. Collections stay on, for what the loop makes."""
    gc.collect()
    gc.freeze()
