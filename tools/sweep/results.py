"""``DIR/results.parquet``: one row per run, written with pyarrow; and resuming from it.

Columns: ``run_id``, ``status`` (ok or error), ``error``, ``controller``, ``grid_point``,
``draw``, ``noise_seed``, one per varied key (SI; a label for override sets; in the
field's metadata its unit, and drawn = 1 for a uniform or normal key), one per metric, and ``spec_hash``. Rows are sorted by run_id.

The file is rewritten whole (a temporary file, then an atomic rename) every
``CHECKPOINT_S`` and at the end, so that an interrupted sweep keeps what it ran and
``--resume`` continues from there. Parquet files cannot be appended to; at ten thousand
rows a rewrite takes milliseconds.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Iterable

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from tools.errors import BenchError
from tools.sweep.metrics import METRICS
from tools.sweep.spec import Distribution, SweepSpec, si_unit, si_value

RESULTS = "results.parquet"
CHECKPOINT_S = 30.0


def _key_values(spec: SweepSpec, key: str) -> tuple[list[Any], str]:
    """Every value a key can take (uniform/normal: numbers) and its SI unit."""
    for k, values in spec.grid:
        if k == key:
            return [si_value(v) for v in values], si_unit(values[0])
    law: Distribution = dict(spec.monte_carlo)[key]
    if law.kind == "choice":
        return [si_value(v) for v in law.options], si_unit(law.options[0])
    return [1.0], si_unit(f"1 {law.unit}") if law.unit else ""


def schema(spec: SweepSpec) -> pa.Schema:
    """The results' columns for a spec (the same in every file and checkpoint of it)."""
    fields = [pa.field("run_id", pa.int64()), pa.field("status", pa.string()), pa.field("error", pa.string()),
              pa.field("controller", pa.string()), pa.field("grid_point", pa.int64()), pa.field("draw", pa.int64()),
              pa.field("noise_seed", pa.int64())]  # fmt: skip
    for key in spec.keys:
        values, unit = _key_values(spec, key)
        numeric = all(isinstance(v, float) for v in values)
        law = dict(spec.monte_carlo).get(key)
        drawn = law is not None and law.kind != "choice"  # continuous: the heat maps bin it
        fields.append(pa.field(key, pa.float64() if numeric else pa.string(),
                               metadata={"unit": (unit or "1") if numeric else "", "drawn": "1" if drawn else "0"}))
    for m in spec.metrics:
        fields.append(pa.field(m, pa.float64(), metadata={"unit": METRICS[m].unit, "doc": METRICS[m].doc}))
    fields.append(pa.field("spec_hash", pa.string()))
    return pa.schema(fields, metadata={"spec": str(spec.path), "base": str(spec.base.path), "spec_hash": spec.hash})


def to_table(rows: Iterable[dict[str, Any]], spec: SweepSpec) -> pa.Table:
    """Rows (the executors' dicts) as a table of ``schema(spec)``, sorted by run_id."""
    sch = schema(spec)
    rows = sorted(rows, key=lambda r: r["run_id"])
    cols: dict[str, list[Any]] = {}
    for f in sch:
        if f.name == "spec_hash":
            cols[f.name] = [spec.hash] * len(rows)
        elif pa.types.is_string(f.type) and f.name in spec.keys:
            cols[f.name] = [str(r[f.name]) for r in rows]
        else:
            cols[f.name] = [r[f.name] for r in rows]
    return pa.table(cols, schema=sch)


def read_existing(out: Path, spec: SweepSpec) -> pa.Table | None:
    """The results already in ``out`` for this spec (None if there are none); a file made
    by another spec is refused, never mixed in."""
    path = out / RESULTS
    if not path.exists():
        return None
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise BenchError(f"{path}: cannot read: {exc}") from None
    hashes = set(table.column("spec_hash").to_pylist()) if "spec_hash" in table.column_names else {None}
    if hashes - {spec.hash}:
        raise BenchError(f"{path}: made by another spec (hash {', '.join(map(str, sorted(hashes, key=str)))}, "
                         f"this one {spec.hash}): use another --out")  # fmt: skip
    return table.cast(schema(spec))


class ResultsWriter:
    """Collects rows and keeps ``DIR/results.parquet`` up to date (existing rows included)."""

    def __init__(self, out: Path, spec: SweepSpec, existing: pa.Table | None):
        self.path = out / RESULTS
        self.spec = spec
        self.existing = existing
        self.rows: list[dict[str, Any]] = []
        self.last = time.monotonic()
        out.mkdir(parents=True, exist_ok=True)

    def add(self, rows: list[dict[str, Any]]) -> None:
        self.rows.extend(rows)
        if time.monotonic() - self.last >= CHECKPOINT_S:
            self.write()

    def table(self) -> pa.Table:
        new = to_table(self.rows, self.spec)
        if self.existing is None or self.existing.num_rows == 0:
            return new
        both = pa.concat_tables([self.existing, new])
        return both.take(pc.sort_indices(both, sort_keys=[("run_id", "ascending")]))

    def write(self) -> pa.Table:
        """Rewrite the file atomically with every row so far; the table written."""
        table = self.table()
        tmp = self.path.with_suffix(".parquet.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.path)
        self.last = time.monotonic()
        return table
