"""The bench's side of BenchControl: the run's key, and authenticated commands with a reason.

``abs-bench run`` uses ``--key-file`` when given, else makes a fresh key for the run in
its output directory (``OUT/bench.key``, mode 0600): never a key from the repository,
and an old capture made under another key can only fail authentication. Every command
sent is remembered, so the run can tell a STOP or RESET it sent from one it did not.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import dbc

RUN_KEY = "bench.key"


def run_key(out: Path, key_file: Path | None) -> Path:
    """The key file of a run: ``key_file`` (checked), or a new one in ``out``."""
    if key_file is not None:
        dbc.load_key(key_file)  # a bad key file is refused before any node starts
        return key_file
    path = out / RUN_KEY
    path.unlink(missing_ok=True)
    dbc.keygen(path)
    return path


class BenchSender:
    """Sends authenticated BenchControl commands on ``bus``, numbered, and remembers them."""

    def __init__(self, bus: Any, key_file: Path) -> None:
        self.bus = bus
        self.tx = dbc.get_codec().transmitter(dbc.SecOC.from_file(key_file))
        self.sent: list[tuple[str, int, str]] = []  # (command, seq, reason)
        self._seq = 0

    def send(self, command: dbc.BenchCommand, mode: dbc.BenchMode,
             reason: dbc.BenchReason = dbc.BenchReason.UNSPECIFIED) -> None:  # fmt: skip
        self._seq = (self._seq + 1) & 0xFF
        self.bus.send(dbc.to_message(*self.tx.encode(dbc.BenchControl(command, mode, self._seq, 0, reason))))
        self.sent.append((command.name, self._seq, reason.name))

    def sent_by_us(self, entry: dict[str, Any] | None) -> bool:
        """Whether a node's logged command (``ended_by``) is one this bench sent."""
        return entry is None or (entry.get("command"), entry.get("seq"), entry.get("reason")) in self.sent
