"""What a sweep shows: a summary table per controller and heat maps of two keys against a metric.

Both read the results table. Heat maps show the worst run in each cell (the metric's
``worse`` direction), because a map is read for where the controller leaves the limit.
A grid or choice key with up to ``MAX_CATEGORIES`` values gets one cell per value; a
drawn key (uniform, normal: ``drawn`` in its field's metadata) ``BINS`` equal bins over
its range.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from tools.sweep.metrics import METRICS
from tools.sweep.spec import MapSpec

BINS = 8
MAX_CATEGORIES = 12

SUMMARY_COLUMNS = ("controller", "runs", "errors", "stopped", "stop_ratio_worst", "stop_ratio_median",
                   "epsilon_worst", "lock_worst_s")  # fmt: skip


def _col(table: pa.Table, name: str) -> np.ndarray:
    return table.column(name).to_numpy(zero_copy_only=False)


def _finite(x: np.ndarray) -> np.ndarray:
    x = x.astype(float)
    return x[np.isfinite(x)]


def summary(table: pa.Table) -> list[dict[str, Any]]:
    """Per controller: runs, error rows, and over the ok rows the fraction stopped, the worst
    and median stop ratio, the worst epsilon and the worst lock above 15 km/h (NaN: not measured)."""
    out = []
    ctrl, status = _col(table, "controller"), _col(table, "status")
    names = set(table.column_names)
    for c in dict.fromkeys(ctrl.tolist()):
        ok = (ctrl == c) & (status == "ok")
        row: dict[str, Any] = {"controller": c, "runs": int((ctrl == c).sum()), "errors": int(((ctrl == c) & ~ok).sum())}

        def pick(metric: str, how: str) -> float:
            if metric not in names:
                return math.nan
            x = _finite(_col(table, metric)[ok])
            return float(getattr(np, how)(x)) if x.size else math.nan

        row["stopped"] = pick("stopped", "mean")
        row["stop_ratio_worst"] = pick("stop_ratio", "max")
        row["stop_ratio_median"] = pick("stop_ratio", "median")
        row["epsilon_worst"] = pick("epsilon", "min")
        row["lock_worst_s"] = pick("max_lock_s_above_15kmh", "max")
        out.append(row)
    return out


def format_summary(rows: list[dict[str, Any]]) -> str:
    """The summary as a markdown table (NaN shown as n/a)."""
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return "n/a" if math.isnan(v) else f"{v:.3f}"
        return str(v)

    lines = ["| " + " | ".join(SUMMARY_COLUMNS) + " |", "|" + "---|" * len(SUMMARY_COLUMNS)]
    lines += ["| " + " | ".join(cell(r[c]) for c in SUMMARY_COLUMNS) + " |" for r in rows]
    return "\n".join(lines)


def _axis(values: np.ndarray, drawn: bool) -> tuple[np.ndarray, list[str]]:
    """Each row's cell index along one key, and the cells' labels."""
    if values.dtype.kind in "fi":
        uniq = np.unique(values[np.isfinite(values)])
        if not drawn and 0 < uniq.size <= MAX_CATEGORIES:
            return np.searchsorted(uniq, values), [f"{u:.4g}" for u in uniq]
        lo, hi = (float(uniq.min()), float(uniq.max())) if uniq.size else (0.0, 1.0)
        edges = np.linspace(lo, hi, BINS + 1)
        idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, BINS - 1)
        return idx, [f"{(a + b) / 2:.4g}" for a, b in zip(edges, edges[1:])]
    uniq_s = sorted(set(values.tolist()))
    pos = {u: i for i, u in enumerate(uniq_s)}
    return np.array([pos[v] for v in values.tolist()]), [str(u) for u in uniq_s]


def cells(table: pa.Table, m: MapSpec, controller: str) -> tuple[np.ndarray, np.ndarray, list[str], list[str]]:
    """Over one controller's ok rows: the worst metric per (y, x) cell (NaN: no finite value
    there) and the count of rows whose metric is NaN (a stop ratio of a car that never stopped)."""
    ok = (_col(table, "controller") == controller) & (_col(table, "status") == "ok")
    xi, xl = _axis(_col(table, m.x), _drawn(table, m.x))
    yi, yl = _axis(_col(table, m.y), _drawn(table, m.y))
    z = _col(table, m.metric).astype(float)
    worse_high = METRICS[m.metric].worse == "high"
    grid = np.full((len(yl), len(xl)), np.nan)
    missing = np.zeros((len(yl), len(xl)), dtype=int)
    for i in np.flatnonzero(ok):
        if not np.isfinite(z[i]):
            missing[yi[i], xi[i]] += 1
            continue
        cur = grid[yi[i], xi[i]]
        if math.isnan(cur) or (z[i] > cur if worse_high else z[i] < cur):
            grid[yi[i], xi[i]] = z[i]
    return grid, missing, xl, yl


def _drawn(table: pa.Table, key: str) -> bool:
    return (table.schema.field(key).metadata or {}).get(b"drawn") == b"1"


def _label(table: pa.Table, key: str) -> str:
    meta = table.schema.field(key).metadata or {}
    unit = meta.get(b"unit", b"").decode()
    return f"{key} [{unit}]" if unit and unit != "1" else key


def heat_map(table: pa.Table, m: MapSpec, path: Path) -> Path:
    """A PNG of the map, one panel per controller on a shared colour scale; a cell's red
    count is its runs without a value (for stop figures: runs that did not stop)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    controllers = list(dict.fromkeys(_col(table, "controller").tolist()))
    panels = [(c, *cells(table, m, c)) for c in controllers]
    finite = np.concatenate([g[np.isfinite(g)] for _, g, _, _, _ in panels] or [np.array([])])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels) + 1.0, 3.8), squeeze=False)
    cmap = "viridis" if METRICS[m.metric].worse == "high" else "viridis_r"  # yellow is worse either way
    im = None
    for ax, (c, grid, missing, xl, yl) in zip(axes[0], panels):
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
        ax.set_xticks(range(len(xl)), xl, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(yl)), yl, fontsize=7)
        ax.set_xlabel(_label(table, m.x))
        ax.set_ylabel(_label(table, m.y))
        ax.set_title(c)
        small = grid.size <= 64
        for (r, k), v in np.ndenumerate(grid):
            if small and np.isfinite(v):
                ax.text(k, r, f"{v:.3g}", ha="center", va="center", fontsize=7, color="w")
            if missing[r, k]:
                ax.text(k, r, f"\n\n{missing[r, k]} NaN" if small else f"{missing[r, k]}", ha="center", va="center",
                        fontsize=6, color="red")  # fmt: skip
    if im is not None:
        fig.colorbar(im, ax=axes[0].tolist(), label=f"{m.metric}, worst per cell")
    fig.suptitle(f"{m.metric} over {m.x} x {m.y} (red: runs without a value)", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def map_file(m: MapSpec) -> str:
    """The PNG's file name for a map."""
    safe = lambda s: "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in s)  # noqa: E731
    return f"map_{safe(m.x)}__{safe(m.y)}__{safe(m.metric)}.png"
