"""(d) The plant's cycle jitter at 1 ms, and cangen's beside it where vcan exists.

The plant: ``abs-plant --mode realtime`` with ``abs-ecu`` on the bus, on a scenario that
brakes for the whole ``seconds`` (snow, whose stop takes 13 s, with its end time set to
``seconds``: a copy written into the output folder), so every period is a braking one.
Jitter is the p99 of |period - 1 ms| between consecutive WheelSpeed frames as the
sniffer stamped them (``tools.analysis.timing.message_cycle_stats``, the analysis ``abs-bench
latency`` uses).

cangen (can-utils) sends ``-n`` frames with WheelSpeed's ID and a 1 ms gap on vcan0, sniffed and
analysed the same way. It sleeps the gap after each frame instead of keeping a schedule,
so its mean period is above 1 ms and that offset is part of its jitter, as it would be
for any node that paces itself so.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import dbc
from tools.analysis.capture_log import read_capture
from tools.analysis.timing import CycleStats, message_cycle_stats
from tools.rig.transport import Transport

from .nodes import run_pair
from .scenario_copy import with_end_time
from .sniffer import open_sniffer

BASE_SCENARIO = "snow"
NOMINAL_US = 1000.0
CANGEN_FRAMES = 5000


@dataclass(frozen=True)
class Jitter:
    """Cycle timing of one sender's WheelSpeed frames as the sniffer saw them."""

    sender: str
    cycle: CycleStats
    capture: str
    detail: str = ""  # the sender's own summary line

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def wheel_speed_cycle(capture: Path, sender: str) -> CycleStats:
    cap = read_capture(capture)
    t = cap.t_us[cap.arbitration_id == dbc.frame_id(dbc.WheelSpeed)]
    return message_cycle_stats(t, NOMINAL_US, sender)


def plant(transport: Transport, python: str, out: Path, seconds: float = 5.0,
          ready_timeout_s: float = 120.0) -> Jitter:  # fmt: skip
    """abs-plant in real time against abs-ecu for ``seconds`` (``nodes.run_pair``)."""
    scenario = str(with_end_time(BASE_SCENARIO, seconds, out))
    run = run_pair(transport, scenario, "realtime", out, "jitter-plant", python=python,
                   ready_timeout_s=ready_timeout_s, run_timeout_s=seconds * 20 + 60)  # fmt: skip
    return Jitter("abs-plant", wheel_speed_cycle(run.capture, "abs-plant"), str(run.capture), run.plant_line)


def cangen_reason(transport: Transport) -> str | None:
    """Why cangen cannot be measured here, or None if it can."""
    if transport.interface != "socketcan":
        return f"no vcan here (transport {transport.interface}): cangen needs a SocketCAN interface"
    if shutil.which("cangen") is None:
        return "cangen not installed (Debian package can-utils)"
    return None


def cangen(transport: Transport, out: Path, frames: int = CANGEN_FRAMES) -> Jitter:
    """``cangen CHANNEL -g 1 -I <WheelSpeed's ID> -L 8 -n FRAMES``, sniffed."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "jitter-cangen.log"
    cmd = ["cangen", transport.channel, "-g", "1", "-I", f"{dbc.frame_id(dbc.WheelSpeed):03X}", "-L", "8", "-n", str(frames)]
    with open_sniffer(path, transport):
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=frames * 0.01 + 60)
        time.sleep(0.1)
    detail = " ".join(cmd) + (f" (status {done.returncode}: {done.stderr.strip()})" if done.returncode else "")
    return Jitter("cangen", wheel_speed_cycle(path, "cangen"), str(path), detail)
