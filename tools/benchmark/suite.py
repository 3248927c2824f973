"""The order of one bench run, every measurement in the same run on the same transport.

1. reaction times (a)-(c): the floor, the naive echo, the ECU, back to back, one driver;
2. the ECU's per-frame profile;
3. cycle jitter (d): the plant in real time, then cangen where vcan exists;
4. lockstep speed (e): cores, in process, then processes on the remote hub and on socketcan;
5. ECU step cost (f).

On the remote transport one hub (``tools.transport.Hub``) serves stages 1-3; each lockstep
run over processes starts its own, as ``abs-bench run`` does. A stage that fails is
recorded with its one-line reason and the others still run; a stage that cannot run here
(cangen without vcan) is recorded as skipped with its reason.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any, Callable

from scenarios.reader import load
from tools.transport import Hub, Transport, vcan_present

from . import echo, ecu_reaction, floor, jitter, lockstep, machine, step_cost
from .frame_profile import profile
from .inputs import offline_inputs
from .roundtrip import WARMUP, measure_peer, request_messages

STAGES = ("reaction", "profile", "jitter", "lockstep", "step_cost")
LOCKSTEP_SCENARIO = "paper-fig5"


class _Recorder:
    """Collects results, skips and errors, and prints progress."""

    def __init__(self, log: Callable[[str], None]) -> None:
        self.log = log
        self.results: dict[str, Any] = {}
        self.skipped: dict[str, str] = {}
        self.errors: dict[str, str] = {}

    def run(self, name: str, fn: Callable[[], Any]) -> Any:
        self.log(f"bench: {name} ...")
        t0 = time.perf_counter()
        try:
            value = fn()
        except Exception as exc:  # noqa: BLE001 - one failed measurement must not lose the others
            text = str(exc).strip().splitlines()
            self.errors[name] = f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")
            self.log(f"bench: {name} failed: {self.errors[name]}")
            return None
        self.log(f"bench: {name} done in {time.perf_counter() - t0:.1f} s")
        return value

    def skip(self, name: str, reason: str) -> None:
        self.skipped[name] = reason
        self.log(f"bench: {name} skipped: {reason}")


def run(out: Path, transport: Transport, *, frames: int = 3000, stages: tuple[str, ...] = STAGES,
        python: str = sys.executable, log: Callable[[str], None] = print) -> dict[str, Any]:  # fmt: skip
    """Run the stages into ``out``; returns the plain result document (see ``report``)."""
    out.mkdir(parents=True, exist_ok=True)
    rec = _Recorder(log)
    t_start = time.perf_counter()
    doc = {
        "transport": {"interface": transport.interface, "channel": transport.channel, "why": transport.reason},
        "machine": machine.describe(),
        "frames": frames,
        "warmup": WARMUP,
        "driver": "closed loop: VehicleSpeedRef + WheelSpeed, wait for the answer, 1 ms pause",
    }
    hub = None
    try:
        if transport.interface == "remote" and not transport.channel and set(stages) & {"reaction", "profile", "jitter"}:
            hub = Hub(out / "hub.txt").start()
            transport = Transport("remote", hub.channel, transport.reason)
        if "reaction" in stages:
            _reaction(rec, out, transport, frames, python)
        if "profile" in stages:
            periods = max(100, min(frames, 2000))
            p = rec.run("profile", lambda: profile(transport.bus_kwargs(), transport.interface, periods))
            rec.results["frame_profile"] = p.to_dict() if p else None
        if "jitter" in stages:
            _jitter(rec, out, transport, python)
    finally:
        if hub is not None:
            hub.stop()
    if "lockstep" in stages:
        _lockstep(rec, out)
    if "step_cost" in stages:
        costs = rec.run("step_cost", step_cost.measure)
        rec.results["step_cost"] = {k: v.to_dict() for k, v in costs.items()} if costs else None
    doc["machine"]["load_average_at_end"] = machine.load_average()
    doc.update(rec.results)
    doc["skipped"] = rec.skipped
    doc["errors"] = rec.errors
    doc["wall_s"] = time.perf_counter() - t_start
    return doc


def _reaction(rec: _Recorder, out: Path, transport: Transport, frames: int, python: str) -> None:
    periods = request_messages(offline_inputs(load(ecu_reaction.SCENARIO)), WARMUP + frames)
    i, ch = transport.interface, transport.channel
    peers = (
        ("floor", "raw AF_CAN socket echo" if i == "socketcan" else "python-can remote client, raw echo",
         floor.argv(python, i, ch)),
        ("naive", "python-can + cantools echo, library defaults", echo.argv(python, i, ch)),
        ("ecu", f"abs-ecu, scenario {ecu_reaction.SCENARIO}", ecu_reaction.argv(python, i, ch)),
    )  # fmt: skip
    results: dict[str, Any] = {}
    for name, what, argv in peers:
        r = rec.run(f"reaction:{name}", lambda: measure_peer(name, what, argv, transport, periods, out / "reaction"))
        if r is not None and name == "ecu":
            r.notes.extend(ecu_reaction.cross_check(Path(r.capture), r.reaction_us, WARMUP))
        results[name] = r.to_dict() if r is not None else None
    rec.results["reaction"] = results


def _jitter(rec: _Recorder, out: Path, transport: Transport, python: str) -> None:
    results: dict[str, Any] = {}
    p = rec.run("jitter:plant", lambda: jitter.plant(transport, python, out / "jitter"))
    results["plant"] = p.to_dict() if p else None
    why = jitter.cangen_reason(transport)
    if why:
        rec.skip("jitter:cangen", why)
        results["cangen"] = None
    else:
        c = rec.run("jitter:cangen", lambda: jitter.cangen(transport, out / "jitter"))
        results["cangen"] = c.to_dict() if c else None
    rec.results["jitter"] = results


def _lockstep(rec: _Recorder, out: Path) -> None:
    doc = load(LOCKSTEP_SCENARIO)
    results: dict[str, Any] = {}
    for name, fn in (("cores", lambda: lockstep.cores(doc)), ("inprocess", lambda: lockstep.inprocess(doc))):
        r = rec.run(f"lockstep:{name}", fn)
        results[name] = r.to_dict() if r else None
    remote = Transport("remote", "", "python-can-remote hub on 127.0.0.1")
    r = rec.run("lockstep:remote", lambda: lockstep.processes(doc, remote, out / "lockstep-remote"))
    results["remote"] = r.to_dict() if r else None
    if vcan_present("vcan0"):
        sc = Transport("socketcan", "vcan0", "socketcan on vcan0")
        r = rec.run("lockstep:socketcan", lambda: lockstep.processes(doc, sc, out / "lockstep-socketcan"))
        results["socketcan"] = r.to_dict() if r else None
    else:
        rec.skip("lockstep:socketcan", "no vcan0 here (the kernel has no CAN); run with --vm for it")
        results["socketcan"] = None
    rec.results["lockstep"] = results
