"""Which bus a run uses, and the python-can-remote hub that stands in for vcan0.

Three transports (``--interface``): ``socketcan`` on vcan0 (the users' setup), ``remote``
(python-can-remote's server on 127.0.0.1 with a virtual bus behind it: the cross-process
bus where the kernel has no CAN), and ``virtual`` (one process, for tests).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tools.errors import BenchError

HUB_HOST = "127.0.0.1"  # loopback only: these machines must not send to any network


@dataclass(frozen=True)
class Transport:
    """A python-can interface and channel, and a line saying why it was chosen."""

    interface: str
    channel: str
    reason: str = ""

    def bus_kwargs(self) -> dict[str, object]:
        kw: dict[str, object] = {"interface": self.interface, "channel": self.channel}
        if self.interface == "socketcan":
            kw["fd"] = True  # the SecOC-secured control messages are CAN FD frames
        return kw


def vcan_present(name: str = "vcan0") -> bool:
    return Path(f"/sys/class/net/{name}").exists()


def choose(interface: str | None, channel: str | None) -> Transport:
    """The transport for a run: as given, else vcan0 when present, else the remote hub."""
    if interface:
        if interface == "socketcan":
            ch = channel or "vcan0"
            if not vcan_present(ch):
                raise BenchError(f"interface socketcan: no {ch} here (create it with 'abs-bench vcan up', or use --interface remote)")
            return Transport("socketcan", ch, f"socketcan on {ch} (as asked)")
        if interface == "remote":
            return Transport("remote", channel or "", "python-can-remote hub on 127.0.0.1 (as asked)")
        if interface == "virtual":
            return Transport("virtual", channel or "abs-bench", "python-can virtual bus (one process)")
        raise BenchError(f"interface {interface!r}: not one of socketcan, remote, virtual")
    if vcan_present("vcan0"):
        return Transport("socketcan", "vcan0", "vcan0 is present: socketcan on vcan0")
    return Transport("remote", "", "no vcan0 here (the kernel has no CAN): python-can-remote hub on 127.0.0.1")


def terminate(proc: subprocess.Popen[bytes], grace_s: float = 5.0) -> int:
    """SIGTERM, then SIGKILL after ``grace_s``; the exit status."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HUB_HOST, 0))
        return int(s.getsockname()[1])


class Hub:
    """A python-can-remote server with a virtual bus, on loopback, started and stopped by us."""

    def __init__(self, log_path: Path | None = None, port: int | None = None):
        self.port = port or free_port()
        self.log_path = log_path
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def channel(self) -> str:
        return f"{HUB_HOST}:{self.port}"

    def start(self, timeout_s: float = 10.0) -> "Hub":
        log = open(self.log_path, "wb") if self.log_path else subprocess.DEVNULL
        cmd = [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", "abs-bench", "-H", HUB_HOST, "-p", str(self.port), "-v"]
        self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"}, process_group=0)  # Ctrl-C: the bench stops it
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise BenchError(f"the python-can-remote hub exited at start (status {self.proc.returncode})")
            try:
                with socket.create_connection((HUB_HOST, self.port), timeout=0.2):
                    return self
            except OSError:
                time.sleep(0.05)
        self.stop()
        raise BenchError(f"the python-can-remote hub did not listen on {self.channel} within {timeout_s:g} s")

    def stop(self) -> None:
        if self.proc is not None:
            terminate(self.proc)

    def __enter__(self) -> "Hub":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
