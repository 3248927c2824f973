"""(d) The plant's cycle jitter at 1 ms, and cangen's beside it where vcan exists.

The plant: ``abs-plant --mode realtime`` with ``abs-ecu`` on the bus, on a scenario that
brakes for the whole ``seconds`` (snow, whose stop takes 13 s, with its end time set to
``seconds``: a copy written into the output folder), so every period is a braking one.
Jitter is the p99 of |period - 1 ms| between consecutive WheelSpeed frames as the
sniffer stamped them (``tools.latency.message_cycle_stats``, the analysis ``abs-bench
latency`` uses).

cangen (can-utils) sends ``-n`` frames with ID 0x0B0 and a 1 ms gap on vcan0, sniffed and
analysed the same way. It sleeps the gap after each frame instead of keeping a schedule,
so its mean period is above 1 ms and that offset is part of its jitter, as it would be
for any node that paces itself so.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from scenarios.reader import resolve
from tools.bench_run import NodeProcess
from tools.capture import Capture
from tools.capture_analysis import read_capture
from tools.latency import CycleStats, message_cycle_stats
from tools.transport import Transport

from . import ecu_reaction

BASE_SCENARIO = "snow"
NOMINAL_US = 1000.0
CANGEN_FRAMES = 5000


@dataclass(frozen=True)
class Jitter:
    """Cycle timing of one sender's 0x0B0 frames as the sniffer saw them."""

    sender: str
    cycle: CycleStats
    capture: str
    detail: str = ""  # the sender's own summary line

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def scenario_for(out: Path, seconds: float) -> Path:
    """A copy of the base scenario that ends after ``seconds`` (before the car stops)."""
    text = resolve(BASE_SCENARIO).read_text()
    text, n = re.subn(r'(?m)^end_time\s*=\s*"[^"]*"', f'end_time = "{seconds:g} s"', text, count=1)
    if n != 1:
        raise ValueError(f"{BASE_SCENARIO}: no end_time line to set")
    path = out / f"jitter-{BASE_SCENARIO}-{seconds:g}s.toml"
    path.write_text(text)
    return path


def wheel_speed_cycle(capture: Path, sender: str) -> CycleStats:
    cap = read_capture(capture)
    t = cap.t_us[cap.arbitration_id == 0x0B0]
    return message_cycle_stats(t, NOMINAL_US, sender)


def plant(transport: Transport, python: str, out: Path, seconds: float = 5.0,
          ready_timeout_s: float = 120.0) -> Jitter:  # fmt: skip
    """abs-plant in real time against abs-ecu for ``seconds``."""
    out.mkdir(parents=True, exist_ok=True)
    scenario = str(scenario_for(out, seconds))
    bus_args = ["--interface", transport.interface, "--channel", transport.channel]
    ecu = NodeProcess("abs-ecu", ecu_reaction.argv(python, transport.interface, transport.channel, scenario),
                      out / "jitter-ecu.txt")  # fmt: skip
    node = NodeProcess("abs-plant", [python, "-m", "plant_emulator.node", "--scenario", scenario, *bus_args,
                                     "--mode", "realtime"], out / "jitter-plant.txt")  # fmt: skip
    path = out / "jitter-plant.log"
    capture = None
    try:
        ecu.start()
        ecu.wait_ready(ready_timeout_s)
        capture = Capture(path, transport.bus_kwargs())
        node.start()
        if node.wait(seconds * 3 + ready_timeout_s) is None:
            raise TimeoutError("abs-plant did not finish")
        time.sleep(0.1)
    finally:
        if capture is not None:
            capture.stop()
        node.stop()
        ecu.stop()
    return Jitter("abs-plant", wheel_speed_cycle(path, "abs-plant"), str(path), node.last_line())


def cangen_reason(transport: Transport) -> str | None:
    """Why cangen cannot be measured here, or None if it can."""
    if transport.interface != "socketcan":
        return f"no vcan here (transport {transport.interface}): cangen needs a SocketCAN interface"
    if shutil.which("cangen") is None:
        return "cangen not installed (Debian package can-utils)"
    return None


def cangen(transport: Transport, out: Path, frames: int = CANGEN_FRAMES) -> Jitter:
    """``cangen CHANNEL -g 1 -I 0B0 -L 8 -n FRAMES``, sniffed."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "jitter-cangen.log"
    cmd = ["cangen", transport.channel, "-g", "1", "-I", "0B0", "-L", "8", "-n", str(frames)]
    with Capture(path, transport.bus_kwargs()):
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=frames * 0.01 + 60)
        time.sleep(0.1)
    detail = " ".join(cmd) + (f" (status {done.returncode}: {done.stderr.strip()})" if done.returncode else "")
    return Jitter("cangen", wheel_speed_cycle(path, "cangen"), str(path), detail)
