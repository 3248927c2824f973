"""Where the ECU's time per frame goes: ``EcuNode.handle`` profiled in process.

The ECU node (paper-fig5, state feedback) runs in this process on its own connection to the
bench's transport; a second connection feeds it the driver's periods (VehicleSpeedRef,
WheelSpeed), a chunk at a time, and waits for them to arrive before the ECU reads them, so
``recv`` is the cost of taking a frame that is already there, not of waiting for it. Each
section is timed with ``perf_counter_ns`` around the call that does it:

* ``recv``: ``bus.recv`` (the transport's receive and python-can's ``Message``);
* ``decode``: ``Receiver.receive_message`` (DLC, E2E CRC and counter, unpack, ranges);
* ``step``: ``EcuCore.step`` (observer + controller + modes);
* ``encode``: ``Codec.encode`` (pack, E2E CRC) of every frame sent;
* ``message``: ``dbc.to_message`` (building the ``can.Message``);
* ``send``: ``bus.send``;
* ``other``: the rest of ``handle`` (dispatch, the frame and input tuples, the period's
  record row, the status frames' bookkeeping), i.e. ``handle`` minus its timed parts.

``encode``, ``message`` and ``send`` come from a subclass whose ``_send`` is
``EcuNode._send`` split into its three calls. Figures are per period (two frames received,
one BrakeCmd sent, plus EcuStatus and EcuDiag every 10th period). The same frames through
an uninstrumented ``EcuNode`` give the plain ``handle`` time beside it, so the timers'
own cost shows.
"""

from __future__ import annotations

import itertools
import select
import time
from collections import Counter
from dataclasses import asdict, dataclass
from typing import Any, Callable

import can
import numpy as np

import dbc
from ecu.config import ecu_config
from ecu.node import EcuNode
from scenarios.reader import load
from tools.latency import percentile

from .inputs import offline_inputs
from .roundtrip import request_messages

SCENARIO = "paper-fig5"
SECTIONS = ("recv", "decode", "step", "encode", "message", "send", "other")
CHUNK = 20  # periods fed at a time
_channels = itertools.count()


class _Timed:
    """An object whose named methods are timed into ``acc``; everything else passes through."""

    def __init__(self, target: Any, acc: Counter[str], **sections: str) -> None:
        self._target = target
        clock = time.perf_counter_ns
        for method, section in sections.items():
            fn = getattr(target, method)

            def timed(*a: Any, _fn: Callable[..., Any] = fn, _s: str = section, **k: Any) -> Any:
                t0 = clock()
                r = _fn(*a, **k)
                acc[_s] += clock() - t0
                return r

            setattr(self, method, timed)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._target, name)


class _ProfiledEcuNode(EcuNode):
    """``EcuNode`` with ``_send``'s three calls timed apart."""

    acc: Counter[str]

    def _send(self, frame: Any) -> None:
        clock = time.perf_counter_ns
        t0 = clock()
        arbitration_id, data = self.codec.encode(frame)
        t1 = clock()
        msg = dbc.to_message(arbitration_id, data)
        t2 = clock()
        self.bus.send(msg)
        t3 = clock()
        acc = self.acc
        acc["encode"] += t1 - t0
        acc["message"] += t2 - t1
        acc["send"] += t3 - t2
        acc["frames_sent"] += 1


@dataclass(frozen=True)
class FrameProfile:
    """Mean time per period in each section [us], and the handle totals per period."""

    transport: str
    periods: int
    sections_us: dict[str, float]
    total_us: float  # sum of the sections
    handle_p50_us: float  # instrumented handle, both frames of a period
    handle_p99_us: float
    plain_handle_mean_us: float  # the same frames through an uninstrumented EcuNode
    plain_handle_p50_us: float
    plain_handle_p99_us: float
    frames_sent_per_period: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _buses(bus_kwargs: dict[str, str] | None) -> tuple[can.BusABC, can.BusABC]:
    if bus_kwargs is None:
        kw = {"interface": "virtual", "channel": f"abs-bench-profile-{next(_channels)}"}
    else:
        kw = dict(bus_kwargs)
    return can.Bus(**kw), can.Bus(**kw)


def _feed(node: EcuNode, feeder: can.BusABC, periods: list[tuple[can.Message, can.Message]],
          on_period: Callable[[int, int, int], None], settle_s: float) -> None:  # fmt: skip
    """Feed ``periods`` a chunk at a time; ``on_period(k, recv_ns, handle_ns)`` after each."""
    bus = node.bus
    clock = time.perf_counter_ns
    try:
        fileno = bus.fileno()
    except NotImplementedError:  # the virtual bus: frames are queued at once
        fileno = -1
    for start in range(0, len(periods), CHUNK):
        chunk = periods[start : start + CHUNK]
        for vsr, ws in chunk:
            feeder.send(vsr)
            feeder.send(ws)
        if isinstance(fileno, int) and fileno >= 0:
            select.select([fileno], [], [], 1.0)
        time.sleep(settle_s)
        for j in range(len(chunk)):
            recv_ns = handle_ns = 0
            for _ in range(2):
                t0 = clock()
                msg = bus.recv(1.0)
                t1 = clock()
                if msg is None:
                    raise RuntimeError("the profile's feeder frames did not arrive")
                node.handle(msg)
                t2 = clock()
                recv_ns += t1 - t0
                handle_ns += t2 - t1
            on_period(start + j, recv_ns, handle_ns)
        while feeder.recv(0) is not None:  # the ECU's answers: drained, not read
            pass


def profile(bus_kwargs: dict[str, str] | None, transport: str, periods: int = 1000, warmup: int = 50,
            settle_s: float = 0.005) -> FrameProfile:  # fmt: skip
    """Profile ``EcuNode.handle`` over ``periods`` periods on the given bus (None: virtual)."""
    doc = load(SCENARIO)
    frames = request_messages(offline_inputs(doc), warmup + periods)
    cfg = ecu_config(doc)

    acc: Counter[str] = Counter()
    handle_ns = np.zeros(len(frames), dtype=np.int64)
    node_bus, feeder = _buses(bus_kwargs)
    try:
        node = _ProfiledEcuNode(cfg, node_bus, exit_on_stop=False)
        node.acc = acc
        node.rx = _Timed(node.rx, acc, receive_message="decode")  # type: ignore[assignment]
        node.core = _Timed(node.core, acc, step="step")  # type: ignore[assignment]

        def profiled(k: int, recv_ns: int, h_ns: int) -> None:
            handle_ns[k] = h_ns
            if k < warmup:
                if k == warmup - 1:
                    acc.clear()  # the warm-up's sections are not counted
                return
            acc["recv"] += recv_ns
            acc["handle"] += h_ns

        _feed(node, feeder, frames, profiled, settle_s)
    finally:
        node_bus.shutdown()
        feeder.shutdown()

    plain_ns = np.zeros(len(frames), dtype=np.int64)
    node_bus, feeder = _buses(bus_kwargs)
    try:
        plain = EcuNode(cfg, node_bus, exit_on_stop=False)

        def record(k: int, recv_ns: int, h_ns: int) -> None:
            plain_ns[k] = h_ns

        _feed(plain, feeder, frames, record, settle_s)
    finally:
        node_bus.shutdown()
        feeder.shutdown()

    n = periods
    timed = acc["decode"] + acc["step"] + acc["encode"] + acc["message"] + acc["send"]
    sections = {s: acc[s] / n / 1e3 for s in SECTIONS if s != "other"}
    sections["other"] = max(0, acc["handle"] - timed) / n / 1e3
    h = handle_ns[warmup:] / 1e3
    p = plain_ns[warmup:] / 1e3
    return FrameProfile(transport, n, sections, sum(sections.values()), percentile(h, 50.0), percentile(h, 99.0),
                        float(p.mean()), percentile(p, 50.0), percentile(p, 99.0), acc["frames_sent"] / n)  # fmt: skip
