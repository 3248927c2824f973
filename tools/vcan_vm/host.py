"""vcan0 on this host itself: does it exist, could it be made, make it (as root)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

from .prereqs import which

IFACE = "vcan0"
SETUP_COMMANDS: tuple[str, ...] = (
    "sudo modprobe vcan",
    "sudo ip link add dev vcan0 type vcan",
    "sudo ip link set vcan0 mtu 72",
    "sudo ip link set up vcan0",
)
_IFF_UP = 0x1
_NET = Path("/sys/class/net")


def _is_up(net: Path = _NET) -> bool:
    try:
        return bool(int((net / IFACE / "flags").read_text(), 16) & _IFF_UP)
    except (OSError, ValueError):
        return False


def vcan0_status(net: Path = _NET) -> tuple[bool, str]:
    """Is vcan0 there and up on this host? The string says its state, or why it is missing."""
    if (net / IFACE).exists():
        if _is_up(net):
            return True, "vcan0 exists and is up"
        return False, "vcan0 exists but is down (sudo ip link set up vcan0)"
    _, why = vcan0_creatable()
    return False, f"vcan0 does not exist; {why}"


def vcan0_creatable() -> tuple[bool, str]:
    """Could vcan0 be created here? Changes nothing: asks ``modprobe -n`` (a dry run)."""
    if Path("/sys/module/vcan").exists():
        kernel_ok, why = True, "the vcan module is loaded"
    else:
        kernel_ok, why = _modprobe(["-n", "vcan"])
    if not kernel_ok:
        return False, why
    if os.geteuid() != 0:
        return False, f"{why}, but creating vcan0 needs root"
    return True, f"{why}; `abs-bench vcan up` can create vcan0"


def bring_up_vcan0() -> tuple[bool, str]:
    """Create vcan0 and set it up: ``modprobe vcan``, ``ip link add``, ``ip link set up``.

    Needs root. Returns (done, what happened or why not), never raises for a kernel without CAN.
    """
    if (_NET / IFACE).exists() and _is_up():
        return True, "vcan0 is already up"
    if os.geteuid() != 0:
        ok, why = _modprobe(["-n", "vcan"])  # a kernel without vcan is the better reason to give
        return False, "creating vcan0 needs root" if ok else why
    ok, why = _modprobe(["vcan"])
    if not ok:
        return False, why
    steps = [] if (_NET / IFACE).exists() else [["link", "add", "dev", IFACE, "type", "vcan"]]
    steps.append(["link", "set", "up", IFACE])
    for step in steps:
        ok, why = _run(["ip", *step])
        if not ok:
            return False, why
    return True, "vcan0 created and up"


def _modprobe(args: list[str]) -> tuple[bool, str]:
    if which("modprobe") is None:
        return False, "modprobe not found (apt-get install kmod)"
    ok, why = _run(["modprobe", *args])
    if ok:
        return True, "the kernel has the vcan module"
    return False, f"the running kernel {os.uname().release} has no vcan module ({why})"


def _run(argv: list[str]) -> tuple[bool, str]:
    path = which(argv[0])
    if path is None:
        return False, f"{argv[0]} not found"
    done = subprocess.run([path, *argv[1:]], capture_output=True, text=True)
    if done.returncode == 0:
        return True, ""
    lines = (done.stderr or done.stdout).strip().splitlines()
    return False, f"`{' '.join(argv)}` failed: {lines[-1] if lines else f'exit status {done.returncode}'}"
