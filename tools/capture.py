"""Recording every frame of a run with python-can's own writers.

A separate bus connection (its own socket, as candump has) feeds a ``can.Notifier``
into ``can.Logger``; it also receives what the bench itself sends on it (BenchControl),
so the capture holds every frame of the run. ``can.Logger`` which picks the format by suffix: candump ``.log`` (default),
``.asc`` or ``.blf``. Stopping flushes and closes the file, so a run interrupted by
Ctrl-C or SIGTERM still leaves a complete, readable capture.
"""

from __future__ import annotations

from pathlib import Path

import can

FORMATS = (".log", ".asc", ".blf")


class Capture:
    """Records everything on the bus into ``path`` from ``start`` to ``stop``."""

    def __init__(self, path: Path, bus_kwargs: dict[str, str]):
        if path.suffix not in FORMATS:
            raise ValueError(f"capture format {path.suffix!r}: not one of {', '.join(FORMATS)}")
        self.path = path
        self.bus = can.Bus(**bus_kwargs, receive_own_messages=True)
        self.writer = can.Logger(str(path))
        self.notifier = can.Notifier(self.bus, [self.writer], timeout=0.05)
        self._stopped = False

    def stop(self) -> None:
        """Stop receiving, flush and close the file; safe to call twice."""
        if self._stopped:
            return
        self._stopped = True
        self.notifier.stop(timeout=2.0)  # also stops (flushes and closes) the writer
        self.bus.shutdown()

    def __enter__(self) -> "Capture":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
