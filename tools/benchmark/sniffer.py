"""The bench's sniffer: a separate connection that records every frame with its receive time.

On socketcan it is ``candump -L`` itself where can-utils is installed: the kernel's receive
timestamp of each frame, written in C, so it keeps up at 1 kHz and more even inside the
TCG guest, where a Python sniffer drops frames from its socket buffer (seen as false gaps).
Two more things keep candump from dropping frames there: a large socket buffer (``-r``),
and its output going to a tmpfs (/dev/shm) while it runs, moved to ``path`` at the stop,
since a write to the host's disk over 9p can stall it for longer than the buffer lasts.
Elsewhere (the remote hub, or no candump) it is ``tools.rig.capture.Capture``, python-can's
own writer on its own connection, which on the hub records the hub's timestamps. Both
write a candump ``.log`` that ``tools.analysis.capture_log.read_capture`` reads.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Union

from tools.rig.capture import Capture
from tools.rig.transport import Transport

CANDUMP_START_S = 0.5  # candump opens its socket at once; this covers a slow guest
CANDUMP_RCVBUF = 8 << 20  # bytes; about 10000 frames (as root candump forces it past rmem_max)
TMPFS = Path("/dev/shm")


class Candump:
    """``candump -L CHANNEL > path`` from construction to ``stop``."""

    def __init__(self, path: Path, channel: str) -> None:
        self.path = path
        where = TMPFS if TMPFS.is_dir() and os.access(TMPFS, os.W_OK) else path.parent
        fd, tmp = tempfile.mkstemp(prefix="abs-bench-candump-", suffix=".log", dir=where)
        self._tmp = Path(tmp)
        self._fh = os.fdopen(fd, "wb")
        self.proc = subprocess.Popen(["candump", "-L", "-r", str(CANDUMP_RCVBUF), channel], stdout=self._fh,
                                     stderr=subprocess.PIPE)  # fmt: skip
        time.sleep(CANDUMP_START_S)
        if self.proc.poll() is not None:
            err = self.proc.stderr.read().decode(errors="replace").strip() if self.proc.stderr else ""
            self._fh.close()
            self._tmp.unlink(missing_ok=True)
            raise RuntimeError(f"candump {channel} exited at start: {err or self.proc.returncode}")

    def stop(self) -> None:
        """SIGTERM (candump flushes its output and exits), then move the file; safe twice."""
        if self._fh.closed:
            return
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stderr:
            self.proc.stderr.close()
        self._fh.close()
        shutil.move(self._tmp, self.path)

    def __enter__(self) -> Candump:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


Sniffer = Union[Candump, Capture]


def describe(transport: Transport) -> str:
    """Which sniffer ``open_sniffer`` uses on ``transport``."""
    if transport.interface == "socketcan" and shutil.which("candump"):
        return "candump -L (kernel SO_TIMESTAMP)"
    if transport.interface == "socketcan":
        return "python-can socketcan bus (kernel SO_TIMESTAMPNS), can.Logger"
    return "python-can remote client (the hub's timestamps), can.Logger"


def open_sniffer(path: Path, transport: Transport) -> Sniffer:
    """Start recording ``transport`` into ``path`` (a .log)."""
    if transport.interface == "socketcan" and shutil.which("candump"):
        return Candump(path, transport.channel)
    return Capture(path, transport.bus_kwargs())
