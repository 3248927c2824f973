"""Per-period records a node keeps beside the bus: its own values, unscaled.

The frames carry scaled, quantised signals; for analysis each node also appends one
row of float64 per period to a raw file (``<name>.f64``, columns in ``<name>.json``).
Rows go through a small write buffer that is flushed every ``FLUSH_ROWS`` rows, so a
node killed with SIGKILL loses at most those last rows, and a reader drops a partial
last row. Shared here because both nodes use it and neither may import the other.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any, Sequence

import numpy as np

FLUSH_ROWS = 50  # 50 ms at 1 ms: what a SIGKILL may cost


class Column:
    """One column of a node's record: its name (unit suffix), what it means, and whether
    it is part of the run's trace (``trace.csv``: the plant's and the ECU's trace columns)."""

    __slots__ = ("name", "meaning", "trace")

    def __init__(self, name: str, meaning: str, trace: bool = True) -> None:
        self.name, self.meaning, self.trace = name, meaning, trace

    def __repr__(self) -> str:
        return f"Column({self.name!r})"


def names(columns: Sequence[Column]) -> tuple[str, ...]:
    return tuple(c.name for c in columns)


class RowRecorder:
    """Append-only float64 rows with named columns, plus a JSON header of metadata."""

    def __init__(self, path: Path, columns: Sequence[str]):
        self.path = Path(path).with_suffix(".f64")
        self.columns = tuple(columns)
        self._pack = struct.Struct(f"<{len(self.columns)}d").pack
        self._meta: dict[str, Any] = {"columns": list(self.columns)}
        self._write_meta()
        self._fh = open(self.path, "wb")
        self._pending = 0

    def _write_meta(self) -> None:
        self.path.with_suffix(".json").write_text(json.dumps(self._meta, default=str))

    def append(self, row: Sequence[float]) -> None:
        self._fh.write(self._pack(*row))
        self._pending += 1
        if self._pending >= FLUSH_ROWS:
            self._fh.flush()
            self._pending = 0

    def update_meta(self, **meta: Any) -> None:
        """Store facts in the header now (rarely: e.g. a new fault-memory entry), so they
        survive a node that is killed before ``close``."""
        self._meta.update(meta)
        self._write_meta()

    def close(self, **meta: Any) -> None:
        """Flush, close, and store end-of-run facts (why it ended, counters) in the header."""
        if not self._fh.closed:
            self._fh.close()
        self._meta.update(meta)
        self._write_meta()


def read_record(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(columns, metadata) of a record written by ``RowRecorder``; a partial row is dropped."""
    path = Path(path).with_suffix(".f64")
    meta = json.loads(path.with_suffix(".json").read_text())
    cols = meta["columns"]
    raw = np.fromfile(path, dtype="<f8")
    n = raw.size // len(cols)
    data = raw[: n * len(cols)].reshape(n, len(cols))
    return {c: data[:, i] for i, c in enumerate(cols)}, meta
