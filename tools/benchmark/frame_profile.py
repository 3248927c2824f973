"""Where the ECU's time per frame goes: ``EcuShell.handle`` profiled in process.

The ECU node (paper-fig5, state feedback) runs in this process on its own connection to the
bench's transport; a second connection feeds it the driver's periods (VehicleSpeedRef,
WheelSpeed), a chunk at a time, and waits for them to arrive before the ECU reads them, so
``recv`` is the cost of taking a frame that is already there, not of waiting for it. Each
section is timed with ``perf_counter_ns`` around the call that does it:

* ``recv``: the node's ``io.recv`` (``dbc.rawcan.FrameIO``: the raw socket on socketcan,
  else python-can's ``bus.recv`` and its ``Message``);
* ``decode``: ``Receiver.receive`` (DLC, E2E CRC and counter, unpack, ranges);
* ``step``: ``EcuCore.step`` (observer + controller + modes);
* ``encode``: ``Codec.encode`` (pack, E2E CRC) of every frame sent;
* ``send``: ``FrameIO.send_all``: the ``struct can_frame`` and the raw socket's ``send``,
  or the ``can.Message`` and ``bus.send``;
* ``other``: the rest of ``handle`` (dispatch, the frame and input records, the period's
  record row, the supervisor, the status frames' bookkeeping), i.e. ``handle`` minus its
  timed parts.

The sections are timed by wrappers put in the node's and the shell's attributes
(``_Timed``). Figures are per period (two frames received,
one BrakeCmd sent, plus EcuStatus and EcuDiag every 10th period), over the warm periods:
those the node takes back to back. The first period of each chunk follows ``wait_s`` of
idling, as every period of a real 1 ms loop follows the node's wait in ``recv``; its
``handle`` time is reported apart (on a shared virtual machine it is several times the
warm one: caches and the vCPU go cold while idle). The same frames through an
uninstrumented shell give the plain ``handle`` time beside it, so the timers' own cost
shows; a third pass under ``cProfile`` names the functions the time goes to (their shares
are cProfile's, whose per-call overhead inflates small functions).

The instruments are Python wrappers put in the node's attributes, which the mypyc build's
native classes refuse. Where that build is in use, the profile runs
in a fresh interpreter with it off (``ABS_BENCH_PURE=1``): it names where the time of the
plain-Python node goes, and ``compiled_plain_handle_p50_us`` (the uninstrumented node, here,
compiled) gives the node as it runs beside it.
"""

from __future__ import annotations

import cProfile
import itertools
import json
import pstats
import select
import subprocess
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Callable

import can
import numpy as np

import dbc
from ecu.bus_node import EcuNode
from ecu.config import ecu_config
from ecu.shell import EcuShell
from scenarios.reader import load
from tools import native
from tools.analysis.timing import percentile

from .inputs import offline_inputs
from .roundtrip import request_messages

SCENARIO = "paper-fig5"
SECTIONS = ("recv", "decode", "step", "encode", "send", "other")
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


class _CountedIO(_Timed):
    """The shell's frame I/O with ``send_all`` timed as ``send`` and its frames counted."""

    def __init__(self, io: Any, acc: Counter[str]) -> None:
        super().__init__(io, acc, send_all="send")
        timed_send_all = self.send_all

        def send_all(frames: list[dbc.CanFrame]) -> None:
            acc["frames_sent"] += len(frames)
            timed_send_all(frames)

        self.send_all = send_all  # type: ignore[method-assign]


def _profiled_shell(cfg: Any, bus: can.BusABC, acc: Counter[str]) -> EcuShell:
    """An ECU shell whose node's decode, step and encode, and whose sends, are timed into ``acc``."""
    node = EcuNode(cfg, exit_on_stop=False)
    node.rx = _Timed(node.rx, acc, receive="decode")  # type: ignore[assignment]
    node.core = _Timed(node.core, acc, step="step")  # type: ignore[assignment]
    node.codec = _Timed(node.codec, acc, encode="encode")  # type: ignore[assignment]
    shell = EcuShell(node, bus)
    shell.io = _CountedIO(shell.io, acc)  # type: ignore[assignment]
    return shell


class _UnderCProfile:
    """A shell whose ``handle`` calls (and nothing else) run under ``cProfile``."""

    def __init__(self, shell: EcuShell, prof: cProfile.Profile) -> None:
        self.io = shell.io
        self._handle = shell.handle
        self._prof = prof

    def handle(self, frame: dbc.CanFrame) -> None:
        self._prof.runcall(self._handle, frame)


@dataclass(frozen=True)
class FrameProfile:
    """Time per period in each section [us]: mean and median over the warm periods (frames
    taken back to back), and the handle time of the periods that follow a wait."""

    transport: str
    periods: int
    sections_mean_us: dict[str, float]
    sections_p50_us: dict[str, float]
    total_mean_us: float  # sum of the section means
    handle_p50_us: float  # instrumented handle, both frames of a period, warm periods
    handle_p99_us: float
    after_wait_handle_p50_us: float  # the first period of each chunk, after settle_s idle
    plain_handle_p50_us: float  # the same frames through an uninstrumented EcuNode, warm
    plain_handle_p99_us: float
    plain_after_wait_handle_p50_us: float
    frames_sent_per_period: float
    wait_s: float
    hot_functions: list[dict[str, Any]]  # cProfile of the plain node: the top functions by own time
    build: str = ""  # the build the sections were measured on (tools/native.py's status)
    compiled_plain_handle_p50_us: float | None = None  # the uninstrumented node in the mypyc build, if used

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _buses(bus_kwargs: dict[str, str] | None) -> tuple[can.BusABC, can.BusABC]:
    if bus_kwargs is None:
        kw = {"interface": "virtual", "channel": f"abs-bench-profile-{next(_channels)}"}
    else:
        kw = dict(bus_kwargs)
    return can.Bus(**kw), can.Bus(**kw)


def _feed(node: EcuShell | _UnderCProfile, feeder: can.BusABC, periods: list[tuple[can.Message, can.Message]],
          on_period: Callable[[int, int, int], None], wait_s: float) -> None:  # fmt: skip
    """Feed ``periods`` a chunk at a time, waiting ``wait_s`` for them to arrive; the node
    takes a chunk's frames back to back; ``on_period(k, recv_ns, handle_ns)`` after each."""
    io = node.io
    clock = time.perf_counter_ns
    try:
        fileno = io.bus.fileno()
    except NotImplementedError:  # the virtual bus: frames are queued at once
        fileno = -1
    for start in range(0, len(periods), CHUNK):
        chunk = periods[start : start + CHUNK]
        for vsr, ws in chunk:
            feeder.send(vsr)
            feeder.send(ws)
        if fileno >= 0:
            select.select([fileno], [], [], 1.0)
        time.sleep(wait_s)
        for j in range(len(chunk)):
            recv_ns = handle_ns = 0
            for _ in range(2):
                t0 = clock()
                f = io.recv(1.0)
                t1 = clock()
                if f is None:
                    raise RuntimeError("the profile's feeder frames did not arrive")
                node.handle([f])
                t2 = clock()
                recv_ns += t1 - t0
                handle_ns += t2 - t1
            on_period(start + j, recv_ns, handle_ns)
        while feeder.recv(0) is not None:  # the ECU's answers: drained, not read
            pass


def _hot_functions(stats: pstats.Stats, top: int) -> list[dict[str, Any]]:
    """The ``top`` functions by own time, with their share of all the profiled time."""
    rows = stats.stats  # type: ignore[attr-defined]
    total = sum(v[2] for v in rows.values()) or 1.0
    out = []
    for (file, line, name), (cc, nc, tt, ct, _) in sorted(rows.items(), key=lambda kv: -kv[1][2])[:top]:
        short = "/".join(Path(file).parts[-2:]) if file.startswith("/") else file
        out.append({"function": f"{short}:{line}({name})", "calls": nc, "own_share": tt / total,
                    "cumulative_share": ct / total})  # fmt: skip
    return out


def profile(bus_kwargs: dict[str, str] | None, transport: str, periods: int = 1000, warmup: int = 50,
            wait_s: float = 0.005, top: int = 12) -> FrameProfile:  # fmt: skip
    """Profile ``EcuNode.handle`` over ``periods`` periods on the given bus (None: virtual);
    in a plain-Python interpreter where the mypyc build is in use (see the module doc)."""
    if not native.compiled():
        return _profile(bus_kwargs, transport, periods, warmup, wait_s, top)
    args = json.dumps([bus_kwargs, transport, periods, warmup, wait_s, top])
    code = ("import json, sys; from tools.benchmark.frame_profile import profile; "
            "print(json.dumps(profile(*json.loads(sys.argv[1])).to_dict()))")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", code, args], capture_output=True, text=True, timeout=900,
                          env=native.plain_env(), check=False)  # fmt: skip
    if done.returncode != 0:
        raise RuntimeError(f"the plain-Python profile failed: {(done.stderr.strip().splitlines() or ['?'])[-1]}")
    pure = FrameProfile(**json.loads(done.stdout.strip().splitlines()[-1]))
    doc = load(SCENARIO)
    frames = request_messages(offline_inputs(doc), warmup + periods)
    plain_ns = np.zeros(len(frames), dtype=np.int64)
    node_bus, feeder = _buses(bus_kwargs)
    try:
        plain = EcuShell(EcuNode(ecu_config(doc), exit_on_stop=False), node_bus)
        _feed(plain, feeder, frames, lambda k, r, h: plain_ns.__setitem__(k, h), wait_s)
    finally:
        node_bus.shutdown()
        feeder.shutdown()
    k = np.arange(len(frames))
    warm = (k >= warmup) & (k % CHUNK != 0)
    return replace(pure, compiled_plain_handle_p50_us=percentile(plain_ns[warm] / 1e3, 50.0))


def _profile(bus_kwargs: dict[str, str] | None, transport: str, periods: int, warmup: int, wait_s: float,
             top: int) -> FrameProfile:  # fmt: skip
    doc = load(SCENARIO)
    frames = request_messages(offline_inputs(doc), warmup + periods)
    cfg = ecu_config(doc)
    n = len(frames)
    per = {s: np.zeros(n, dtype=np.int64) for s in (*SECTIONS, "handle", "sent")}
    acc: Counter[str] = Counter()

    node_bus, feeder = _buses(bus_kwargs)
    try:
        node = _profiled_shell(cfg, node_bus, acc)

        def profiled(k: int, recv_ns: int, h_ns: int) -> None:
            per["recv"][k], per["handle"][k] = recv_ns, h_ns
            timed = 0
            for s in ("decode", "step", "encode", "send"):
                per[s][k] = acc[s]
                timed += acc[s]
            per["other"][k] = max(0, h_ns - timed)
            per["sent"][k] = acc["frames_sent"]
            acc.clear()

        _feed(node, feeder, frames, profiled, wait_s)
    finally:
        node_bus.shutdown()
        feeder.shutdown()

    plain_ns = np.zeros(n, dtype=np.int64)
    node_bus, feeder = _buses(bus_kwargs)
    prof = cProfile.Profile()
    try:
        plain = EcuShell(EcuNode(cfg, exit_on_stop=False), node_bus)

        def record(k: int, recv_ns: int, h_ns: int) -> None:
            plain_ns[k] = h_ns

        _feed(plain, feeder, frames, record, wait_s)
        _feed(_UnderCProfile(EcuShell(EcuNode(cfg, exit_on_stop=False), node_bus), prof), feeder, frames,
              lambda *a: None, wait_s)  # fmt: skip
    finally:
        node_bus.shutdown()
        feeder.shutdown()

    k = np.arange(n)
    warm = (k >= warmup) & (k % CHUNK != 0)
    cold = (k >= warmup) & (k % CHUNK == 0)
    mean = {s: float(per[s][warm].mean()) / 1e3 for s in SECTIONS}
    p50 = {s: float(np.median(per[s][warm])) / 1e3 for s in SECTIONS}
    h, p = per["handle"] / 1e3, plain_ns / 1e3
    return FrameProfile(
        transport=transport,
        periods=periods,
        sections_mean_us=mean,
        sections_p50_us=p50,
        total_mean_us=sum(mean.values()),
        handle_p50_us=percentile(h[warm], 50.0),
        handle_p99_us=percentile(h[warm], 99.0),
        after_wait_handle_p50_us=percentile(h[cold], 50.0),
        plain_handle_p50_us=percentile(p[warm], 50.0),
        plain_handle_p99_us=percentile(p[warm], 99.0),
        plain_after_wait_handle_p50_us=percentile(p[cold], 50.0),
        frames_sent_per_period=float(per["sent"][k >= warmup].mean()),
        wait_s=wait_s,
        hot_functions=_hot_functions(pstats.Stats(prof), top),
        build=native.status()[1],
    )
