"""The ECU's diagnostic task: the UDS server (``ecu.uds``) on a connection of its own,
in a process the control loop preempts.

An ECU runs its diagnostic manager in an OS task below the control task's priority, so a
tester's requests take only the CPU time the control loop leaves. Here that task is a
process forked by ``abs-ecu`` (``DiagProcess``) under ``SCHED_IDLE``: Linux runs it only
when no normal task wants the CPU, so a control loop woken by a WheelSpeed takes the CPU at
once. It reads the ECU's state on the diagnostic board (``ecu.diag_board``) and has its
own bus connection, filtered to the tester's requests (the control loop's connection
refuses the diagnostic frames, ``dbc.open_bus(refuse=...)``). Measured in ``abs-bench
bench``'s ``uds`` stage (README, "Diagnostics beside control").

The transport (``DiagTask``): on SocketCAN with the kernel's ISO-TP (the can-isotp
module) a CAN_ISOTP socket, where the kernel does segmentation, flow control and timing;
elsewhere (the remote hub, python-can's virtual bus, SocketCAN without the module)
can-isotp's user-space stack (``ecu.uds.UdsLink``) over python-can.
"""

from __future__ import annotations

import multiprocessing
import os
import select
import signal
import sys
import time
from collections.abc import Callable
from typing import Any

import can
import isotp

import dbc

from .config import EcuConfig
from .diag_board import DiagBoard
from .uds import PADDING, UdsLink, UdsServer

REQUEST_ID = dbc.frame_id(dbc.UdsRequest)
RESPONSE_ID = dbc.frame_id(dbc.UdsResponse)
DIAG_IDS = (REQUEST_ID, RESPONSE_ID)  # what the control loop's connection refuses
IDLE_WAIT_S = 0.2  # the task's longest sleep: how soon it sees a stop
BUSY_WAIT_S = 2e-3  # while a transfer is under way (the user-space stack's timers)
READY_S = 60.0  # a fork and a bus open; seconds inside the TCG guest


class DiagTask:
    """The UDS server on its own connection to ``interface``/``channel``; ``run`` serves
    until ``stop()`` is true. Opening raises ``dbc.BusOpenError`` (one line)."""

    def __init__(self, cfg: EcuConfig, board: DiagBoard, interface: str | None, channel: str | None) -> None:
        self.server = UdsServer(cfg, board.read)
        self._kernel_errors = 0
        self.sock: isotp.socket | None = None
        self.bus: can.BusABC | None = None
        self.link: UdsLink | None = None
        if interface == "socketcan" and channel and dbc.kernel_isotp():
            sock = isotp.socket()
            sock.set_opts(txpad=PADDING)  # 8-byte frames, as the DBC declares
            sock.set_fc_opts(bs=0, stmin=0)  # a tester may send a long request in one go
            try:
                sock.bind(channel, isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=REQUEST_ID, txid=RESPONSE_ID))
            except OSError as exc:
                sock.close()
                raise dbc.BusOpenError(f"cannot open ISO-TP on {channel}: {exc.strerror}") from None
            self.sock = sock
            self.transport = f"kernel ISO-TP on {channel}"
        else:
            self.bus = dbc.open_bus(interface, channel, can_filters=dbc.bus.passing_only(REQUEST_ID))
            self.link = UdsLink(self.server)
            self.transport = f"can-isotp user-space stack on {self.bus.channel_info}"

    @property
    def requests(self) -> int:
        return self.server.requests

    @property
    def errors(self) -> int:
        """Broken transfers (timeouts, unexpected frames); the tester retries."""
        return self.link.errors if self.link is not None else self._kernel_errors

    def run(self, stop: Callable[[], bool]) -> None:
        if self.sock is not None:
            self._run_kernel(self.sock, stop)
        else:
            assert self.bus is not None and self.link is not None
            self._run_user_space(self.bus, self.link, stop)

    def _run_kernel(self, sock: isotp.socket, stop: Callable[[], bool]) -> None:
        while not stop():
            if not select.select([sock], [], [], IDLE_WAIT_S)[0]:
                continue
            try:
                req = sock.recv()
                if req is None:
                    continue
                resp = self.server.handle(bytes(req), time.monotonic())
                if resp is not None:
                    sock.send(resp)
            except OSError:  # a broken transfer (the kernel's N_Bs, N_Cr timeouts)
                self._kernel_errors += 1

    def _run_user_space(self, bus: can.BusABC, link: UdsLink, stop: Callable[[], bool]) -> None:
        while not stop():
            msg = bus.recv(BUSY_WAIT_S if link.busy else IDLE_WAIT_S)
            while msg is not None:
                link.feed(msg.arbitration_id, bytes(msg.data))
                msg = bus.recv(0.0)
            if link.busy:
                for f in link.service(time.monotonic()):
                    bus.send(dbc.message_of(f))

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
        if self.bus is not None:
            self.bus.shutdown()


def lowest_priority() -> str:
    """Put this process under SCHED_IDLE (it runs only when no normal task wants a CPU), else
    at nice 19 where that is not allowed; the policy's name."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        return "SCHED_IDLE"
    except (AttributeError, OSError):  # not Linux, or not allowed
        os.nice(19)
        return "nice 19"


def _serve(cfg: EcuConfig, board: DiagBoard, interface: str | None, channel: str | None, conn: Any) -> None:
    """The forked process: lowest priority, its own connection, until SIGTERM or the ECU is gone."""
    parent = os.getppid()
    stopping = False

    def on_term(signum: int, frame: Any) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the ECU, which stops this task
    policy = lowest_priority()
    try:
        task = DiagTask(cfg, board, interface, channel)
    except dbc.BusOpenError as exc:
        conn.send(("error", str(exc)))
        return
    conn.send(("ready", f"{task.transport}, {policy}"))
    try:
        task.run(lambda: stopping or os.getppid() != parent)
    except can.CanError as exc:
        print(f"abs-ecu: diagnostics: error: bus failed: {exc}", file=sys.stderr, flush=True)
    finally:
        task.close()
    print(f"abs-ecu: diagnostics: {task.requests} UDS requests served, {task.errors} broken transfers", flush=True)


class DiagProcess:
    """The diagnostic task as a forked child of the ECU's process (see the module doc).
    Start it before the ECU opens its own bus (a fork of a process without threads or
    sockets)."""

    def __init__(self, cfg: EcuConfig, board: DiagBoard, interface: str | None, channel: str | None) -> None:
        ctx = multiprocessing.get_context("fork")
        self._conn, child = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_serve, args=(cfg, board, interface, channel, child), name="abs-ecu-diag",
                                daemon=True)  # fmt: skip
        self.description = ""

    def start(self) -> DiagProcess:
        """Fork and wait until the task serves; ``dbc.BusOpenError`` when it cannot."""
        self.proc.start()
        if not self._conn.poll(READY_S):
            self.stop()
            raise dbc.BusOpenError(f"the diagnostic task did not start within {READY_S:g} s")
        kind, text = self._conn.recv()
        if kind != "ready":
            self.stop()
            raise dbc.BusOpenError(text)
        self.description = text
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        if self.proc.is_alive():
            self.proc.terminate()
        self.proc.join(timeout_s)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
