"""The machine a bench ran on: CPU, cores, Python, kernel, load, and whether inside the guest."""

from __future__ import annotations

import os
import platform
from pathlib import Path
from typing import Any

from tools import native
from tools.vcan_vm.initscript import JOB_PARAM


def cpu_model() -> str:
    """The first ``model name`` of /proc/cpuinfo (``platform.processor()`` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def in_guest() -> bool:
    """True inside the abs-bench QEMU guest (its kernel command line names the job)."""
    try:
        return f"{JOB_PARAM}=" in Path("/proc/cmdline").read_text()
    except OSError:
        return False


def load_average() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def describe() -> dict[str, Any]:
    """Plain JSON-ready facts about this machine, now."""
    import can
    import cantools

    return {
        "cpu_model": cpu_model(),
        "cores": os.cpu_count(),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "kernel": f"{platform.system()} {platform.release()}",
        "inside_guest": in_guest(),
        "load_average_1_5_15": load_average(),
        "python_can": can.__version__,
        "cantools": cantools.__version__,
        "native_build": native.status()[1],  # the mypyc build of the hot modules (tools/native.py)
    }
