"""A node's frames on its bus: through python-can, or straight on the CAN_RAW socket under
a python-can ``socketcan`` bus.

python-can opens, configures and closes every bus. On socketcan (without filters) a node
then writes and reads ``struct can_frame`` on that bus's own socket, as can-utils do.
Written by hand because python-can's ``SocketcanBus.send`` and ``recv`` run some fifty
lines of Python per frame (a ``can.Message``, its checks, a timestamp) that a node with a
1 ms deadline does not need: inside the QEMU guest they cost 235 us and 264 us a frame
against 21 us for the syscall (README, "Timing and latency"), most of a period. Elsewhere
(the remote hub, the virtual bus, the in-process link) everything goes through python-can.
"""

from __future__ import annotations

import select
import socket
import struct
from typing import Final

import can

from .codec import to_message

_FRAME: Final = struct.Struct("=IB3x8s")  # struct can_frame: can_id, len, 3 pad bytes, data[8]
_HEAD: Final = struct.Struct("=IB")
CAN_EFF_FLAG: Final = 0x80000000
CAN_RTR_FLAG: Final = 0x40000000
CAN_ERR_FLAG: Final = 0x20000000
CANFD_MTU: Final = 72  # read whole whatever comes, a CAN FD frame too

# Received.flags
EXTENDED: Final = 1
ERROR: Final = 2
REMOTE: Final = 4


class Received:
    """One frame as a node reads it: identifier, payload, and EXTENDED/ERROR/REMOTE flags."""

    __slots__ = ("arbitration_id", "data", "flags")

    arbitration_id: int
    data: bytes | bytearray
    flags: int

    def __init__(self, arbitration_id: int, data: bytes | bytearray, flags: int) -> None:
        self.arbitration_id = arbitration_id
        self.data = data
        self.flags = flags


def flags_of(msg: can.Message) -> int:
    """The Received flags of a python-can message."""
    return (EXTENDED if msg.is_extended_id else 0) | (ERROR if msg.is_error_frame else 0) | (
        REMOTE if msg.is_remote_frame else 0
    )


def received(msg: can.Message) -> Received:
    """A python-can message as a node reads it."""
    return Received(msg.arbitration_id, msg.data, flags_of(msg))


def raw_socket(bus: can.BusABC) -> socket.socket | None:
    """The CAN_RAW socket of a python-can socketcan bus, or None: another interface, or
    filters set (python-can may apply part of them in software)."""
    try:
        from can.interfaces.socketcan import SocketcanBus
    except ImportError:  # not Linux
        return None
    if type(bus) is not SocketcanBus or bus.filters:
        return None
    sock: socket.socket = bus.socket
    return sock


def decode_frame(buf: bytes) -> Received:
    """A ``struct can_frame`` (or ``canfd_frame``) as read from a CAN_RAW socket."""
    can_id, length = _HEAD.unpack_from(buf)
    flags = (EXTENDED if can_id & CAN_EFF_FLAG else 0) | (ERROR if can_id & CAN_ERR_FLAG else 0) | (
        REMOTE if can_id & CAN_RTR_FLAG else 0
    )
    return Received(can_id & (0x1FFFFFFF if flags & EXTENDED else 0x7FF), buf[8 : 8 + length], flags)


def encode_frame(arbitration_id: int, data: bytes) -> bytes:
    """A classic 8-byte data frame with a standard identifier."""
    return _FRAME.pack(arbitration_id, 8, data)


class FrameIO:
    """Send and receive a node's frames on ``bus``, on its raw socket where it has one."""

    def __init__(self, bus: can.BusABC, sock: socket.socket | None = None) -> None:
        self.bus = bus
        self.sock = sock if sock is not None else raw_socket(bus)

    @property
    def raw(self) -> bool:
        return self.sock is not None

    def send(self, arbitration_id: int, data: bytes) -> None:
        sock = self.sock
        if sock is None:
            self.bus.send(to_message(arbitration_id, data))
            return
        try:
            sock.send(encode_frame(arbitration_id, data))
        except OSError as exc:
            raise can.CanOperationError(f"Failed to transmit: {exc.strerror}", exc.errno) from exc

    def send_message(self, msg: can.Message) -> None:
        """A python-can message as it is (the fault injector's frames: error frames too)."""
        self.bus.send(msg)

    def recv(self, timeout: float | None) -> Received | None:
        """The next frame within ``timeout`` seconds (None: wait as long as it takes)."""
        sock = self.sock
        if sock is None:
            msg = self.bus.recv(timeout)
            return None if msg is None else received(msg)
        try:
            if timeout is None or timeout > 0.0:
                if not select.select([sock], [], [], timeout)[0]:
                    return None
            buf = sock.recv(CANFD_MTU, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return None
        except OSError as exc:
            raise can.CanOperationError(f"Failed to receive: {exc.strerror}", exc.errno) from exc
        return decode_frame(buf)
