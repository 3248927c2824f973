"""Filter the guest's serial console: hide boot noise, pass the command's output through live."""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Callable

from .initscript import FAIL_MARKER

_ESCAPES = re.compile(rb"\x1b(\[[0-9;?]*[A-Za-z]|[A-Za-z])")  # SeaBIOS clears the screen


class ConsoleFilter:
    """Feed it raw console bytes; it writes only what lies between the job's two markers.

    Before the start marker every line is kept (the last few) to explain a failed boot.
    The serial line turns "\\n" into "\\r\\n"; that is undone. The end marker may follow
    output on the same line (a command whose output lacks a final newline).
    """

    def __init__(self, start: bytes, end: bytes, write: Callable[[bytes], None], *, verbose: bool = False) -> None:
        self._start = start
        self._end = end
        self._write = write
        self._verbose = verbose
        self._buf = b""
        self._cr = b""  # a trailing "\r" held until we know whether "\n" follows
        self.started = False
        self.ended = False
        self.failure: str | None = None
        self.tail: deque[str] = deque(maxlen=20)

    def feed(self, data: bytes) -> None:
        """Take the next chunk of console output."""
        data = self._cr + data
        self._cr = b""
        if data.endswith(b"\r"):
            data, self._cr = data[:-1], b"\r"
        self._buf += data.replace(b"\r\n", b"\n")
        if not self.started:
            self._scan_boot()
        if self.started and not self.ended:
            self._pass_through()
        if self.ended:
            self._scan_after()

    def finish(self) -> None:
        """The console closed: flush what was held back if the end marker never came."""
        if self.started and not self.ended:
            self._write(self._buf + self._cr)
        self._buf = self._cr = b""

    def _scan_boot(self) -> None:
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            if self._start in line:
                self.started = True
                return
            self._note(line)

    def _pass_through(self) -> None:
        at = self._buf.find(self._end)
        if at >= 0:
            self._write(self._buf[:at])
            self._remember(self._buf[:at])
            self._buf = self._buf[at + len(self._end):]
            self.ended = True
            return
        keep = _held_suffix(self._buf, self._end)
        out, self._buf = self._buf[: len(self._buf) - keep], self._buf[len(self._buf) - keep:]
        if out:
            self._write(out)
            self._remember(out)

    def _scan_after(self) -> None:
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            self._note(line)

    def _remember(self, out: bytes) -> None:
        """Keep the command's last lines too: they explain a guest that died mid-command."""
        for line in out.splitlines()[-3:]:
            text = line.decode("utf-8", "replace").strip()
            if text:
                self.tail.append(text)

    def _note(self, line: bytes) -> None:
        text = _ESCAPES.sub(b"", line).decode("utf-8", "replace").rstrip("\r")
        if FAIL_MARKER in text and self.failure is None:
            self.failure = text.split(FAIL_MARKER, 1)[1].strip()
        if text.strip():
            self.tail.append(text)
        if self._verbose:
            self._write(line + b"\n")


def _held_suffix(buf: bytes, marker: bytes) -> int:
    """Length of the longest end of ``buf`` that could be the beginning of ``marker``."""
    for size in range(min(len(buf), len(marker) - 1), 0, -1):
        if marker.startswith(buf[-size:]):
            return size
    return 0
