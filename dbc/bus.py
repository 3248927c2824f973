"""Opening a python-can bus for a node, with python-can's own configuration as default."""

from __future__ import annotations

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
