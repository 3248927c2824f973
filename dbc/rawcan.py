"""A node's frames on its bus: through python-can, or straight on the CAN_RAW socket under
a python-can ``socketcan`` bus.

python-can opens, configures and closes every bus. On socketcan (without filters) a node
then writes and reads ``struct can_frame`` on that bus's own socket, as can-utils do.
CAN FD frames (the SecOC-secured control messages are 16 bytes) are ``struct canfd_frame``
(72 bytes, the socket has ``CAN_RAW_FD_FRAMES`` on: python-can's ``fd=True``, see
``dbc.bus.open_bus``); the kernel tells the two apart by the size written or read.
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
from typing import Any, Final

import can

from .codec import to_message

_FRAME: Final = struct.Struct("=IB3x8s")  # struct can_frame: can_id, len, 3 pad bytes, data[8]
_FDFRAME: Final = struct.Struct("=IBB2x64s")  # struct canfd_frame: can_id, len, flags, 2 reserved, data[64]
_HEAD: Final = struct.Struct("=IB")
CAN_MTU: Final = 16
CANFD_BRS: Final = 0x01  # canfd_frame.flags: bit-rate switch (the DBC's CANFD_BRS)
CANFD_FDF: Final = 0x04  # canfd_frame.flags: this is an FD frame (kernel >= 6.2 sets it; older ignore it)
CAN_EFF_FLAG: Final = 0x80000000
CAN_RTR_FLAG: Final = 0x40000000
CAN_ERR_FLAG: Final = 0x20000000
CANFD_MTU: Final = 72  # read whole whatever comes, a CAN FD frame too

# CanFrame.flags
EXTENDED: Final = 1
ERROR: Final = 2
REMOTE: Final = 4
FD: Final = 8  # a CAN FD frame (as read; a node's frames longer than 8 bytes are sent as FD)


class CanFrame:
    """One frame as a node reads and writes it: identifier, payload, EXTENDED/ERROR/REMOTE
    flags. The one form a frame takes between a bus and a node (``ecu.bus_node``,
    ``plant_emulator.bus_node``); the I/O shells turn it into a socket write or a
    ``can.Message`` and back."""

    __slots__ = ("arbitration_id", "data", "flags")

    arbitration_id: int
    data: bytes | bytearray
    flags: int

    def __init__(self, arbitration_id: int, data: bytes | bytearray, flags: int = 0) -> None:
        self.arbitration_id = arbitration_id
        self.data = data
        self.flags = flags

    def __repr__(self) -> str:
        return f"CanFrame(0x{self.arbitration_id:X}, {bytes(self.data).hex()}, flags={self.flags})"


def flags_of(msg: can.Message) -> int:
    """The CanFrame flags of a python-can message."""
    return (EXTENDED if msg.is_extended_id else 0) | (ERROR if msg.is_error_frame else 0) | (
        REMOTE if msg.is_remote_frame else 0
    ) | (FD if msg.is_fd else 0)


def frame_of(msg: can.Message) -> CanFrame:
    """A python-can message as a node reads it."""
    return CanFrame(msg.arbitration_id, msg.data, flags_of(msg))


def message_of(frame: CanFrame) -> can.Message:
    """A node's frame as a python-can message (error and remote frames and extended IDs too)."""
    f = frame.flags & ~FD  # an FD frame is told by its length (dbc.codec.to_message)
    if not f:
        return to_message(frame.arbitration_id, frame.data)
    return can.Message(arbitration_id=frame.arbitration_id, data=bytes(frame.data), dlc=len(frame.data),
                       is_extended_id=bool(f & EXTENDED), is_error_frame=bool(f & ERROR),
                       is_remote_frame=bool(f & REMOTE))  # fmt: skip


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


def decode_frame(buf: bytes) -> CanFrame:
    """A ``struct can_frame`` (or ``canfd_frame``) as read from a CAN_RAW socket."""
    can_id, length = _HEAD.unpack_from(buf)
    flags = (EXTENDED if can_id & CAN_EFF_FLAG else 0) | (ERROR if can_id & CAN_ERR_FLAG else 0) | (
        REMOTE if can_id & CAN_RTR_FLAG else 0
    )
    if len(buf) > CAN_MTU:
        flags |= FD
    return CanFrame(can_id & (0x1FFFFFFF if flags & EXTENDED else 0x7FF), buf[8 : 8 + length], flags)


def encode_frame(arbitration_id: int, data: bytes) -> bytes:
    """A data frame with a standard identifier: classic for 8 bytes, else CAN FD with BRS."""
    n = len(data)
    if n > 8:
        return _FDFRAME.pack(arbitration_id, n, CANFD_BRS | CANFD_FDF, data)
    return _FRAME.pack(arbitration_id, 8, data)


class FrameIO:
    """Send and receive a node's frames on ``bus``, on its raw socket where it has one."""

    def __init__(self, bus: can.BusABC, sock: socket.socket | None = None) -> None:
        self.bus = bus
        self.sock = sock if sock is not None else raw_socket(bus)
        self._poll: Any = select.poll()  # typeshed's select.poll object, registered once
        if self.sock is not None:
            self._poll.register(self.sock, select.POLLIN)

    @property
    def raw(self) -> bool:
        return self.sock is not None

    def send(self, frame: CanFrame) -> None:
        """One frame: on the raw socket when it is a plain data frame, else through python-can."""
        sock = self.sock
        if sock is None or frame.flags & ~FD:
            self.bus.send(message_of(frame))
            return
        try:
            sock.send(encode_frame(frame.arbitration_id, bytes(frame.data)))
        except OSError as exc:
            raise can.CanOperationError(f"Failed to transmit: {exc.strerror}", exc.errno) from exc

    def send_all(self, frames: list[CanFrame]) -> None:
        for f in frames:
            self.send(f)

    def recv(self, timeout: float | None) -> CanFrame | None:
        """The next frame within ``timeout`` seconds (None: wait as long as it takes).

        On the raw socket: ``poll`` says whether a frame is there before it is read, so the
        common empty check (``timeout`` 0, the drain after each frame) costs one syscall and
        no exception; inside the TCG guest a ``recv`` that fails with EAGAIN costs 71 us,
        ``poll(0)`` 13 us, ``select`` 20-40 us. ``poll`` counts whole milliseconds, so a
        wait of 1 ms or more polls for its whole milliseconds (returning up to 1 ms early,
        the callers wait again for the rest) and a shorter one uses ``select``, exact to the
        microsecond (the plant's pacing needs that)."""
        sock = self.sock
        if sock is None:
            msg = self.bus.recv(timeout)
            return None if msg is None else frame_of(msg)
        try:
            if timeout is None:
                self._poll.poll()
            elif timeout >= 1e-3:
                if not self._poll.poll(int(timeout * 1e3)):
                    return None
            elif timeout > 0.0:
                if not select.select([sock], [], [], timeout)[0]:
                    return None
            elif not self._poll.poll(0):
                return None
            buf = sock.recv(CANFD_MTU, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return None
        except OSError as exc:
            raise can.CanOperationError(f"Failed to receive: {exc.strerror}", exc.errno) from exc
        return decode_frame(buf)
