"""A point-to-point CAN link inside one thread, for lockstep runs in one process.

Written by hand because python-can has no bus for this: its ``virtual`` interface is
built for threads and processes of one program, so every ``send`` deep-copies the
message and goes through a locked ``queue.Queue`` per receiver (about 10 us a frame
here, more than the ECU's whole step). Here sender and receivers share one thread and
never change a message once it is sent (the nodes build a fresh ``can.Message`` per
frame), so a frame is handed over as it is, by appending it to each peer's deque.
"""

from __future__ import annotations

import time
from collections import deque

import can


class LoopbackBus(can.BusABC):
    """One end of the link; ``link()`` makes the ends. Never blocks: ``recv`` returns
    None at once when nothing is queued (in one thread nobody could send meanwhile)."""

    def __init__(self, channel: str = "loopback") -> None:
        super().__init__(channel=channel)
        self.channel_info = f"in-process loopback {channel}"
        self._rx: deque[can.Message] = deque()
        self.peers: list[LoopbackBus] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not msg.timestamp:
            msg.timestamp = time.time()  # stamped as a receiving driver would, once for all peers
        for peer in self.peers:
            peer._rx.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        rx = self._rx
        return (rx.popleft() if rx else None), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # BusABC.recv's timeout loop reads the clock twice per call; with nothing that
        # can arrive while we wait, one look at the queue is the whole answer.
        rx = self._rx
        while rx:
            msg = rx.popleft()
            if self._filters is None or self._matches_filters(msg):
                return msg
        return None


def link(n: int = 2, channel: str = "loopback") -> list[LoopbackBus]:
    """``n`` ends of one link: what any end sends, every other end receives."""
    ends = [LoopbackBus(f"{channel}-{i}") for i in range(n)]
    for end in ends:
        end.peers = [e for e in ends if e is not end]
    return ends
