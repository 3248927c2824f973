"""Fault declarations: a scenario's ``[[faults]]`` tables or ``--fault KIND@START[+DURATION][:ARG]``.

START and DURATION are times with a unit (``1.2s``, ``300ms``); DURATION defaults to one
ECU period (a single frame) for frame faults and to the rest of the run otherwise. ARG's
meaning depends on the kind (a rate, a number of periods, a value in rad/s). Frame and
sensor faults are applied by the plant's I/O shell to the frames it sends; process faults
(``ecu_kill``, ``plant_kill``) by ``abs-bench run``. Nothing here touches a pure core.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .reader import UNITS, Document, ScenarioError

# kind -> (what it does, the meaning of ARG, ARG's default)
KINDS: dict[str, tuple[str, str, float]] = {
    "drop": ("WheelSpeed frames not sent", "the share of frames dropped, 0..1 (1: all in the window)", 1.0),
    "delay": ("WheelSpeed frames sent ARG periods late", "delay in periods", 3.0),
    "duplicate": ("each WheelSpeed sent twice", "-", 0.0),
    "reorder": ("WheelSpeed frames of two periods swapped", "-", 0.0),
    "corrupt": ("a payload bit flipped after the CRC (bad CRC)", "-", 0.0),
    "freeze_counter": ("the E2E alive counter stuck", "-", 0.0),
    "stuck_value": ("the wheel-speed signal stuck at its value when the fault starts (valid CRC)", "-", 0.0),
    "dropout": ("sensor status DROPOUT (no tooth edges), speed 0", "-", 0.0),
    "spike": ("wheel speed off by ARG rad/s (valid CRC)", "offset in rad/s", 30.0),
    "silence": ("the plant sends nothing at all", "-", 0.0),
    "error_frames": ("error frames sent beside every WheelSpeed", "-", 0.0),
    "ecu_kill": ("the ECU process killed, restarted after DURATION", "-", 0.0),
    "plant_kill": ("the plant process killed", "-", 0.0),
}
FRAME_KINDS = frozenset(KINDS) - {"ecu_kill", "plant_kill"}
SINGLE_FRAME = frozenset({"drop", "delay", "corrupt", "spike", "duplicate", "reorder"})  # default: one period


@dataclass(frozen=True, slots=True)
class Fault:
    """One fault: ``kind`` over [start_s, start_s + duration_s), with its argument."""

    kind: str
    start_s: float
    duration_s: float
    arg: float

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s

    def label(self) -> str:
        dur = "" if math.isinf(self.duration_s) else f"+{self.duration_s:g}s"
        return f"{self.kind}@{self.start_s:g}s{dur}" + (f":{self.arg:g}" if self.arg != KINDS[self.kind][2] else "")


_SPEC = re.compile(r"^(?P<kind>[a-z_]+)@(?P<start>[0-9.]+\s*[a-z]+)(\+(?P<dur>[0-9.]+\s*[a-z]+))?(:(?P<arg>[-+0-9.eE]+))?$")


def _time(text: str, where: str) -> float:
    m = re.match(r"^([0-9.]+)\s*([a-z]+)$", text.strip())
    if not m or m.group(2) not in UNITS["s"]:
        raise ScenarioError(f"{where}: time {text!r} needs a unit (s, ms, us)")
    return float(m.group(1)) * UNITS["s"][m.group(2)]


def _default_duration(kind: str, period_s: float) -> float:
    return period_s if kind in SINGLE_FRAME else math.inf


def parse_fault(text: str, period_s: float = 1e-3) -> Fault:
    """``KIND@START[+DURATION][:ARG]``, e.g. ``drop@1.2s+50ms:0.5``; one-line errors."""
    m = _SPEC.match(text.strip())
    where = f"--fault {text!r}"
    if not m:
        raise ScenarioError(f"{where}: expected KIND@START[+DURATION][:ARG], e.g. drop@1.2s+50ms")
    kind = m.group("kind")
    if kind not in KINDS:
        raise ScenarioError(f"{where}: unknown fault kind {kind!r} (known: {', '.join(KINDS)})")
    start = _time(m.group("start"), where)
    dur = _time(m.group("dur"), where) if m.group("dur") else _default_duration(kind, period_s)
    arg = float(m.group("arg")) if m.group("arg") else KINDS[kind][2]
    return _checked(Fault(kind, start, dur, arg), where)


def _checked(f: Fault, where: str) -> Fault:
    if not (math.isfinite(f.start_s) and f.duration_s > 0 and math.isfinite(f.arg)):
        raise ScenarioError(f"{where}: start, duration and argument must be finite, duration > 0")
    if f.kind == "drop" and not 0.0 < f.arg <= 1.0:
        raise ScenarioError(f"{where}: drop's argument is a share of frames in (0, 1], got {f.arg:g}")
    if f.kind == "delay" and (f.arg < 1 or f.arg != int(f.arg)):
        raise ScenarioError(f"{where}: delay's argument is a whole number of periods >= 1, got {f.arg:g}")
    return f


def read_faults(doc: Document, period_s: float) -> tuple[Fault, ...]:
    """The scenario's ``[[faults]]``: kind, start, optional duration and arg."""
    out = []
    for sec in doc.tables("faults"):
        kind = sec.choice("kind", KINDS)
        start = sec.quantity("start", "s", min=0.0)
        dur = sec.quantity("duration", "s", _default_duration(kind, period_s), positive=True)
        arg = sec.number("arg", KINDS[kind][2])
        sec.text("note")
        sec.done()
        out.append(_checked(Fault(kind, start, dur, arg), f"{doc.path}: [[faults]] {kind}"))
    return tuple(out)
