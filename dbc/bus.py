"""Opening a python-can bus for a node, with python-can's own configuration as default,
and the node process's heap made ready for its loop."""

from __future__ import annotations

import ctypes
import gc
import socket
import struct

import can

CAN_INV_FILTER = 0x20000000  # linux/can.h: a filter's can_id bit that inverts the filter
CAN_EFF_FLAG = 0x80000000
SFF_BITS = 11


class BusOpenError(Exception):
    """The bus could not be opened; the message is one line naming interface and channel."""


def open_bus(interface: str | None = None, channel: str | None = None, *, refuse: tuple[int, ...] = (),
             **kwargs: object) -> can.BusABC:  # fmt: skip
    """``can.Bus`` with the given interface and channel; what is not given comes from
    python-can's configuration (CAN_INTERFACE, CAN_CHANNEL, its config file). On socketcan
    the socket takes CAN FD frames (the SecOC-secured control messages are FD).

    ``refuse``: standard identifiers this connection never receives (the ECU's control
    loop and the diagnostic frames its diagnostic task serves). On socketcan an inverted
    kernel filter on the socket (``refuse_on_socket``; python-can's own filters stay unset,
    so ``dbc.FrameIO`` keeps the raw socket); elsewhere python-can receive filters passing
    everything else (``passing_all_but``), which the remote hub applies in its own process."""
    args: dict[str, object] = {k: v for k, v in (("interface", interface), ("channel", channel)) if v}
    try:
        kind = interface or can.util.load_config(config=dict(args)).get("interface")  # python-can's config decides
        if kind == "socketcan":
            kwargs.setdefault("fd", True)
        elif refuse:
            kwargs["can_filters"] = passing_all_but(refuse)
        bus = can.Bus(**args, **kwargs)  # type: ignore[arg-type]  # python-can's own keywords, checked there
        if refuse and kind == "socketcan":
            refuse_on_socket(bus.socket, refuse)  # type: ignore[attr-defined]  # SocketcanBus's socket
        return bus
    except Exception as exc:  # python-can raises OSError, CanError, ValueError, ImportError... here
        where = f"{interface or '(python-can config)'} {channel or ''}".strip()
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BusOpenError(f"cannot open the bus {where}: {detail}") from None
    except BaseException as exc:  # e.g. the remote client's websocket errors are not all Exceptions
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        where = f"{interface or '(python-can config)'} {channel or ''}".strip()
        raise BusOpenError(f"cannot open the bus {where}: {type(exc).__name__}") from None


# CPython runs a Python signal handler only from the interpreter's loop, or where a C call
# asks (a poll interrupted by the signal does). The ECU's loop is compiled (mypyc) and on
# the raw socket calls only compiled code and C, so a SIGINT that lands while it computes,
# not blocked in a poll, stays pending for as long as the loop meets no bytecode (mypyc
# issue 579: an ECU once ignored Ctrl-C for 120 s in the guest). The C API's own check,
# through ctypes: no library exposes it.
_check_signals = ctypes.pythonapi.PyErr_CheckSignals
_check_signals.argtypes = ()
_check_signals.restype = ctypes.c_int


def run_signal_handlers() -> None:
    """Run the handlers of signals that came while a compiled loop computed (the ECU's shell
    calls this on its idle wake-ups and every few dozen batches); a handler's exception
    propagates."""
    _check_signals()


def settle_heap() -> None:
    """Move everything the node has built so far (the imports, the DBC, the configuration,
    the socket: about 43,000 objects) out of the garbage collector's reach, just before its
    loop (``gc.freeze``, the pattern of forking servers). A full collection would walk them
    all: 16-33 ms on this 2 vCPU host, 12-30x that in the TCG guest, several periods of the
    loop in which no frame is read or sent. Collections stay on, for what the loop makes."""
    gc.collect()
    gc.freeze()


def passing_only(can_id: int) -> list[dict[str, int | bool]]:
    """python-can receive filters (``can_filters``) that pass the one standard identifier."""
    return [{"can_id": can_id, "can_mask": (1 << SFF_BITS) - 1, "extended": False}]


def passing_all_but(refused: tuple[int, ...]) -> list[dict[str, int | bool]]:
    """python-can receive filters (``can_filters``) that pass every frame but the standard
    identifiers ``refused``: the complement as prefixes of the 11-bit identifier (at most
    11 filters an identifier), and every extended identifier."""
    full = (1 << SFF_BITS) - 1
    out: list[dict[str, int | bool]] = []

    def walk(prefix: int, depth: int) -> None:
        mask = (full << (SFF_BITS - depth)) & full
        inside = [i for i in refused if i & mask == prefix]
        if not inside:
            out.append({"can_id": prefix, "can_mask": mask, "extended": False})
        elif depth < SFF_BITS:
            walk(prefix, depth + 1)
            walk(prefix | 1 << (SFF_BITS - depth - 1), depth + 1)

    walk(0, 0)
    return [*out, {"can_id": 0, "can_mask": 0, "extended": True}]


def refuse_on_socket(sock: socket.socket, refused: tuple[int, ...]) -> None:
    """An inverted CAN_RAW filter: every frame passes but the standard identifiers
    ``refused``, which must differ in only their lowest bits (one filter: identifier and
    mask, ``CAN_INV_FILTER``; the kernel ORs several, so two inverted ones would pass all).
    Error frames are not affected (their own CAN_RAW_ERR_FILTER)."""
    common = (1 << SFF_BITS) - 1
    for i in refused:
        common &= ~(i ^ refused[0])
    if len(set(refused)) != 1 << (SFF_BITS - bin(common).count("1")):  # the mask covers more than them
        raise ValueError(f"{[hex(i) for i in refused]}: not one identifier and mask")
    sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER,
                    struct.pack("=II", (refused[0] & common) | CAN_INV_FILTER, common | CAN_EFF_FLAG))  # fmt: skip


def kernel_isotp() -> bool:
    """Whether this kernel has ISO-TP sockets (the ``can-isotp`` module, Linux >= 5.10)."""
    proto = getattr(socket, "CAN_ISOTP", None)
    if proto is None:
        return False
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_DGRAM, proto).close()
        return True
    except OSError:
        return False
