"""``dbc.rawcan``: a node's frames through python-can or on the raw socket, the same frames.

This kernel has no CAN, so the raw path is driven here through a datagram socket pair
carrying ``struct can_frame`` bytes exactly as a CAN_RAW socket does; on vcan0 (the guest)
the nodes' tests in ``tests/test_vcan.py`` run it for real.
"""

from __future__ import annotations

import socket
import struct

import can
import pytest

import dbc
from dbc.rawcan import ERROR, EXTENDED, REMOTE, FrameIO, decode_frame, encode_frame, raw_socket


@pytest.fixture
def pair():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    yield a, b
    a.close()
    b.close()


def test_frames_sent_on_the_raw_socket_are_struct_can_frame(pair):
    a, b = pair
    io = FrameIO(can.Bus(interface="virtual", channel="rawcan-test-1"), sock=a)
    assert io.raw
    fid, data = dbc.get_codec().encode(dbc.BrakeCmd(3, dbc.EcuMode.ABS_ACTIVE, 77, 512.5, dbc.FaultFlag.NONE))
    io.send(dbc.CanFrame(fid, data))
    can_id, length, flags, payload = struct.unpack("=IBB2x64s", b.recv(72))  # a secured message: canfd_frame
    assert (can_id, length, flags & 0x01, payload[:length]) == (fid, 16, 0x01, data)


def test_received_raw_frames_decode_with_their_flags(pair):
    a, b = pair
    io = FrameIO(can.Bus(interface="virtual", channel="rawcan-test-2"), sock=a)
    b.send(encode_frame(0x0B0, bytes(range(8))))
    b.send(struct.pack("=IB3x8s", 0x1ABCDE | 0x80000000, 4, b"\x01\x02\x03\x04" + bytes(4)))
    b.send(struct.pack("=IB3x8s", 0x20000004, 8, bytes(8)))  # an error frame (controller problem)
    b.send(struct.pack("=IB3x8s", 0x123 | 0x40000000, 0, bytes(8)))
    got = [io.recv(1.0) for _ in range(4)]
    assert [(f.arbitration_id, bytes(f.data), f.flags) for f in got if f is not None] == [
        (0x0B0, bytes(range(8)), 0),
        (0x1ABCDE, b"\x01\x02\x03\x04", EXTENDED),
        (0x004, bytes(8), ERROR),
        (0x123, b"", REMOTE),
    ]
    assert io.recv(0.0) is None and io.recv(0.01) is None  # nothing more: no blocking, no error


def test_without_a_raw_socket_the_same_frames_go_through_python_can():
    with can.Bus(interface="virtual", channel="rawcan-test-3") as node_bus, \
            can.Bus(interface="virtual", channel="rawcan-test-3") as peer:  # fmt: skip
        io = FrameIO(node_bus)
        assert not io.raw and raw_socket(node_bus) is None  # only a socketcan bus has one
        io.send(dbc.CanFrame(dbc.frame_id(dbc.BrakeCmd), bytes(8)))
        msg = peer.recv(1.0)
        assert msg is not None and (msg.arbitration_id, bytes(msg.data), msg.is_extended_id) == (0x0A0, bytes(8), False)
        peer.send(can.Message(arbitration_id=0x7FF, data=b"\xff", is_extended_id=False))
        f = io.recv(1.0)
        assert f is not None and (f.arbitration_id, bytes(f.data), f.flags) == (0x7FF, b"\xff", 0)


def test_decode_frame_reads_a_can_fd_frame_whole():
    buf = struct.pack("=IBBBB64s", 0x0B0, 12, 0, 0, 0, bytes(range(64)))
    f = decode_frame(buf)
    assert (f.arbitration_id, bytes(f.data), f.flags) == (0x0B0, bytes(range(12)), dbc.FD)


def test_the_capture_widens_a_socket_buffer_and_leaves_other_buses_alone():
    from tools.rig.capture import widen_receive_buffer

    class FakeSocketcan:  # only the attribute the capture uses: a python-can socketcan bus's socket
        def __init__(self) -> None:
            self.socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)

    fake = FakeSocketcan()
    try:
        before = fake.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        granted = widen_receive_buffer(fake, 1 << 20)  # type: ignore[arg-type]
        assert granted is not None and granted >= before
    finally:
        fake.socket.close()
    with can.Bus(interface="virtual", channel="rawcan-test-4") as bus:
        assert widen_receive_buffer(bus) is None
