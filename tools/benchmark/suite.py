"""The order of one bench run, every measurement in the same run on the same transport.

1. reaction times (a)-(c): the floor, the naive echo, the ECU without and with SecOC in turn, in
   rounds, one driver;
2. the ECU's per-frame profile; the ECU's reaction with and without a UDS tester (g);
3. cycle jitter (d): the plant in real time, then cangen where vcan exists;
4. lockstep speed (e): cores, in process, then processes on the remote hub and on socketcan;
5. ECU step cost (f).

On the remote transport one hub (``tools.rig.transport.Hub``) serves stages 1-3; each lockstep
run over processes starts its own, as ``abs-bench run`` does. A stage that fails is
recorded with its one-line reason and the others still run; a stage that cannot run here
(cangen without vcan) is recorded as skipped with its reason.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Callable

from scenarios.reader import load
from tools.rig.bench_control import run_key
from tools.rig.session import READY_TIMEOUT_S
from tools.rig.transport import Hub, Transport, vcan_present

from . import echo, ecu_reaction, floor, jitter, lockstep_speed, machine, sniffer, step_cost, uds_load
from .frame_profile import profile
from .inputs import offline_inputs
from .roundtrip import WARMUP, RoundTrip, measure_peer, request_messages, start_message
from .scenario_copy import with_end_time
from .secured import SecuredPeriods

STAGES = ("reaction", "profile", "uds", "jitter", "lockstep", "step_cost")
LOCKSTEP_SCENARIO = "paper-fig5"


@dataclass(frozen=True)
class Sizes:
    """How much each stage measures: on the host about 1 minute in all; inside the TCG guest,
    where Python runs tens of times slower and a process takes 20-30 s to start, fewer
    periods in one round, a 1 s lockstep run on socketcan only and one pass of step timing
    (about 6 minutes there)."""

    frames: int = 3000  # periods per reaction peer, all rounds together
    rounds: int = 3  # floor, naive, ECU in turn this many times (each a fresh process)
    lockstep_seconds: float | None = None  # None: the scenario's own end time
    step_calls: int = 20000  # at least this many timed EcuCore.step calls per feedback
    lockstep_transports: tuple[str, ...] = ("remote", "socketcan")  # with processes (socketcan: where vcan0 is)

    @classmethod
    def default(cls, inside_guest: bool, frames: int | None = None) -> Sizes:
        # In the guest the hub's lockstep (measured by the host's run) is left out: each run
        # over processes costs there about 1.5 minutes, mostly in starting Python.
        base = cls(500, 1, 1.0, 1, ("socketcan",)) if inside_guest else cls()
        return base if frames is None else replace(base, frames=frames)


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


def run(out: Path, transport: Transport, *, sizes: Sizes | None = None, stages: tuple[str, ...] = STAGES,
        python: str = sys.executable, log: Callable[[str], None] = print) -> dict[str, Any]:  # fmt: skip
    """Run the stages into ``out``; returns the plain result document (see ``table``)."""
    out.mkdir(parents=True, exist_ok=True)
    sizes = sizes or Sizes.default(machine.in_guest())
    frames = sizes.frames
    rec = _Recorder(log)
    t_start = time.perf_counter()
    doc = {
        "transport": {"interface": transport.interface, "channel": transport.channel, "why": transport.reason},
        "machine": machine.describe(),
        "frames": frames,
        "warmup": WARMUP,
        "sizes": asdict(sizes),
        "driver": "closed loop: VehicleSpeedRef + WheelSpeed, wait for the answer, 1 ms pause",
        "sniffer": sniffer.describe(transport),
    }
    hub = None
    try:
        if transport.interface == "remote" and not transport.channel and set(stages) & {"reaction", "profile", "uds", "jitter"}:
            hub = Hub(out / "hub.txt").start()
            transport = Transport("remote", hub.channel, transport.reason)
        if "reaction" in stages:
            _reaction(rec, out, transport, frames, sizes.rounds, python)
        if "profile" in stages:
            periods = max(100, min(frames, 2000))
            p = rec.run("profile", lambda: profile(transport.bus_kwargs(), transport.interface, periods))
            rec.results["frame_profile"] = p.to_dict() if p else None
        if "uds" in stages:
            inputs = offline_inputs(load(ecu_reaction.SCENARIO))
            rec.results["uds"] = rec.run("uds", lambda: uds_load.measure(transport, inputs, frames, sizes.rounds, python,
                                                                         out / "uds", rec.log))  # fmt: skip
        if "jitter" in stages:
            _jitter(rec, out, transport, python)
    finally:
        if hub is not None:
            hub.stop()
    if "lockstep" in stages:
        _lockstep(rec, out, sizes)
    if "step_cost" in stages:
        costs = rec.run("step_cost", lambda: step_cost.measure(sizes.step_calls))
        rec.results["step_cost"] = {k: v.to_dict() for k, v in costs.items()} if costs else None
    doc["machine"]["load_average_at_end"] = machine.load_average()
    doc.update(rec.results)
    doc["skipped"] = rec.skipped
    doc["errors"] = rec.errors
    doc["wall_s"] = time.perf_counter() - t_start
    return doc


def _reaction(rec: _Recorder, out: Path, transport: Transport, frames: int, rounds: int, python: str) -> None:
    inputs = offline_inputs(load(ecu_reaction.SCENARIO))
    i, ch = transport.interface, transport.channel
    where = out / "reaction"
    where.mkdir(parents=True, exist_ok=True)
    key = run_key(where, None)  # the secured peer's key, fresh for this run (as abs-bench keygen makes it)
    peers = (
        ("floor", "raw AF_CAN socket echo" if i == "socketcan" else "python-can remote client, raw echo",
         floor.argv(python, i, ch)),
        ("naive", "python-can + cantools echo, library defaults", echo.argv(python, i, ch)),
        ("ecu", f"abs-ecu --no-auth, scenario {ecu_reaction.SCENARIO}", ecu_reaction.argv(python, i, ch)),
        ("ecu_secoc", f"abs-ecu --key-file, scenario {ecu_reaction.SCENARIO}, SecOC frames made at send time",
         ecu_reaction.argv(python, i, ch, key_file=key)),
    )  # fmt: skip
    rounds = max(1, min(rounds, frames))
    per_round = [frames // rounds + (r < frames % rounds) for r in range(rounds)]
    parts: dict[str, list[Any]] = {name: [] for name, _, _ in peers}
    for r, n in enumerate(per_round):
        periods = request_messages(inputs, WARMUP + n)
        secured = SecuredPeriods(inputs, WARMUP + n, key)
        tag = f"-{r + 1}" if rounds > 1 else ""
        for name, what, argv in peers:
            label = f"reaction:{name}" + (f" (round {r + 1}/{rounds})" if rounds > 1 else "")
            # the secured peer's frames are made as they are sent; the others' ahead, as before
            driven, start = (secured, secured.start) if name == "ecu_secoc" else (periods, start_message)
            part = rec.run(label, lambda: measure_peer(name, what, argv, transport, driven, where, tag=tag, start=start))
            if part is None:
                rec.errors.setdefault(f"reaction:{name}", rec.errors.pop(label))
                continue
            if name.startswith("ecu"):
                part.notes.extend(ecu_reaction.cross_check(Path(part.captures[0]), part.reaction_us, WARMUP,
                                                           key if name == "ecu_secoc" else None))  # fmt: skip
            parts[name].append(part)
    rec.results["reaction"] = {name: (RoundTrip.merge(p).to_dict() if p else None) for name, p in parts.items()}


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


def _lockstep(rec: _Recorder, out: Path, sizes: Sizes) -> None:
    seconds = sizes.lockstep_seconds
    if seconds is None:
        doc = load(LOCKSTEP_SCENARIO)
    else:
        doc = load(with_end_time(LOCKSTEP_SCENARIO, seconds, out / "lockstep"))
    results: dict[str, Any] = {}
    for name, fn in (("cores", lambda: lockstep_speed.cores(doc)), ("inprocess", lambda: lockstep_speed.inprocess(doc)),
                     ("inprocess_secoc", lambda: lockstep_speed.inprocess(doc, transport="inprocess_secoc",
                                                                          authenticated=True)),
                     ("inprocess_pure", lambda: lockstep_speed.inprocess_pure(doc))):  # fmt: skip
        r = rec.run(f"lockstep:{name}", fn)
        results[name] = r.to_dict() if r else None
    slow = _slow_start(rec)
    for name, transport in (("remote", Transport("remote", "", "python-can-remote hub on 127.0.0.1")),
                            ("socketcan", Transport("socketcan", "vcan0", "socketcan on vcan0"))):  # fmt: skip
        why = ""
        if name not in sizes.lockstep_transports:
            why = "left out inside the guest (about 1.5 min there); the host's run measures it"
        elif name == "socketcan" and not vcan_present("vcan0"):
            why = "no vcan0 here (the kernel has no CAN); run with --vm for it"
        if why:
            rec.skip(f"lockstep:{name}", why)
            results[name] = None
            continue
        where = out / f"lockstep-{name}"
        if slow:
            r = rec.run(f"lockstep:{name}", lambda: lockstep_speed.own_processes(doc, transport, where, slow))
        else:
            r = rec.run(f"lockstep:{name}", lambda: lockstep_speed.processes(doc, transport, where))
        results[name] = r.to_dict() if r else None
    rec.results["lockstep"] = results


def _slow_start(rec: _Recorder) -> str:
    """Why ``run_bench`` cannot start the nodes here, if this run's abs-ecu start shows it
    (its 20 s wait is cut fine: a node that took 75 % of it once may take all of it next)."""
    ecu = (rec.results.get("reaction") or {}).get("ecu")
    if ecu and ecu["start_s"] >= 0.75 * READY_TIMEOUT_S:
        return (f"abs-ecu took {ecu['start_s']:.0f} s to start in this run, and run_bench waits "
                f"{READY_TIMEOUT_S:g} s (tools.rig.session.READY_TIMEOUT_S) for each node")
    return ""
