"""A sweep's spec: a TOML file read and checked into a ``SweepSpec``.

::

    base = "dry"                      # a built-in scenario name or a path (relative to the spec)
    mode = "offline"                  # or "lockstep" (the two bus nodes in one process)
    controllers = ["smc"]
    metrics = ["stopped", "stop_ratio"]   # default: all of tools.sweep.metrics.METRICS
    maps = ["vehicle.M_v,actuator.tau,stop_ratio"]   # heat maps: KEY1,KEY2,METRIC

    [set]                             # the same for every run
    "observer.feedback" = "sliding"

    [grid]                            # every combination of these
    "vehicle.M_v" = ["1200 kg", "1500 kg", "1950 kg"]

    [monte_carlo]                     # `runs` draws of these, from `seed`
    runs = 100
    seed = 1
    "actuator.tau" = { uniform = ["0 ms", "20 ms"] }
    "sensor.noise_std" = { normal = ["0.2 rad/s", "0.05 rad/s"] }
    surface = { choice = [
        { label = "wet", "tyre.surface" = "wet" },
        { label = "paper", tyre = { model = "paper", lambda_p = 0.1 }, "road.mu_peak" = 0.8 },
    ] }

Keys are the scenario keys of ``--set`` (``TABLE.KEY``, ``ecu.TABLE.KEY`` too), quoted or
as nested tables; values are written as in a scenario file. A list of tables is a list of
override sets: each has a ``label`` (the value its column holds) and dotted keys, a key
naming a whole table replacing it. Every key and value is tried on the base scenario here
(uniform: both ends; normal: the mean; grid and choice: every value), so a wrong one is
refused before anything runs, in one line naming the spec and the key.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ecu.config import ecu_config
from plant_emulator.config import plant_config
from scenarios.common import read_run
from scenarios.faults import read_faults
from scenarios.overrides import Override, apply_overrides
from scenarios.reader import SECTIONS, UNITS, Document, ScenarioError, load
from tools.errors import BenchError
from tools.sweep.metrics import METRICS

MODES = ("offline", "lockstep")
# The controllers of the issue on robust braking; those the tree's ECU lacks give error rows.
CONTROLLERS = ("smc", "paper", "bangbang", "rule-based", "off")
DISTRIBUTIONS = ("uniform", "normal", "choice")
TOP_KEYS = ("base", "mode", "controllers", "metrics", "maps", "set", "grid", "monte_carlo")


class SpecError(BenchError):
    """A sweep spec is unreadable or holds a wrong key or value; one line naming file and key."""


@dataclass(frozen=True)
class OverrideSet:
    """A labelled group of overrides set together (one option of a grid or a choice)."""

    label: str
    overrides: tuple[Override, ...]


Value = Any  # a value as a scenario file writes it, or an OverrideSet


@dataclass(frozen=True)
class Distribution:
    """A Monte Carlo key's law: uniform [lo, hi], normal [mean, sd] (numbers in ``unit``,
    "" for a bare number), or a choice among ``options``."""

    kind: str
    a: float = 0.0
    b: float = 0.0
    unit: str = ""
    options: tuple[Value, ...] = ()


@dataclass(frozen=True)
class MapSpec:
    """A heat map: two varied keys against a metric."""

    x: str
    y: str
    metric: str


@dataclass(frozen=True)
class SweepSpec:
    """A checked spec. ``grid`` and ``monte_carlo`` keep the file's key order."""

    path: Path
    base: Document
    mode: str
    controllers: tuple[str, ...]
    metrics: tuple[str, ...]
    fixed: tuple[Override, ...]
    grid: tuple[tuple[str, tuple[Value, ...]], ...]
    runs: int  # Monte Carlo draws per grid point and controller (1 without [monte_carlo])
    seed: int
    monte_carlo: tuple[tuple[str, Distribution], ...]
    maps: tuple[MapSpec, ...]
    hash: str  # of the spec's content and the base scenario's, as every row records it

    @property
    def keys(self) -> tuple[str, ...]:
        """The varied keys, one result column each."""
        return tuple(k for k, _ in self.grid) + tuple(k for k, _ in self.monte_carlo)

    @property
    def total_runs(self) -> int:
        n = len(self.controllers) * self.runs
        for _, values in self.grid:
            n *= len(values)
        return n


def override(key: str, value: Any) -> Override:
    """One scenario key set to a value as a file writes it (``--set``'s form, built directly)."""
    return Override(tuple(key.split(".")), value, f"{key}={value!r}")


def load_spec(path: str | Path, *, runs: int | None = None, mode: str | None = None) -> SweepSpec:
    """Read and check a spec; ``runs`` replaces [monte_carlo] runs (a smaller sweep of the
    same spec), ``mode`` the spec's mode. Both count in the spec's hash."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: cannot read: {exc}") from None
    if runs is not None:
        if not isinstance(data.get("monte_carlo"), dict):
            raise SpecError(f"{path}: --runs needs a [monte_carlo] table")
        if runs < 1:
            raise SpecError(f"{path}: --runs must be >= 1, got {runs}")
        data["monte_carlo"]["runs"] = runs
    if mode is not None:
        data["mode"] = mode
    return _Reader(path, data).spec()


class _Reader:
    def __init__(self, path: Path, data: dict[str, Any]):
        self.path, self.data = path, data

    def error(self, where: str, problem: str) -> SpecError:
        return SpecError(f"{self.path}: {where}: {problem}")

    def spec(self) -> SweepSpec:
        d = self.data
        for key in d:
            if key not in TOP_KEYS:
                raise self.error(key, f"unknown key (known: {', '.join(TOP_KEYS)})")
        base = self.base()
        mode = d.get("mode", "offline")
        if mode not in MODES:
            raise self.error("mode", f"{mode!r} is not one of {', '.join(MODES)}")
        controllers = self.names("controllers", CONTROLLERS, ["smc"])
        metrics = self.names("metrics", tuple(METRICS), list(METRICS))
        fixed = tuple(override(k, v) for k, v in self.flat("set", leaf=lambda v: not isinstance(v, dict)))
        for o in fixed:
            self.check(base, "[set]", o.key, (o,))
        base_fixed = apply_overrides(base, fixed)
        grid = []
        for key, values in self.flat("grid", leaf=lambda v: not isinstance(v, dict)):
            if not isinstance(values, list) or not values:
                raise self.error(f"[grid] {key}", "expected a non-empty list of values")
            options = tuple(self.option(base_fixed, "[grid]", key, v) for v in values)
            grid.append((key, options))
        runs, seed, mc = self.monte_carlo(base_fixed)
        if not set(k for k, _ in grid).isdisjoint(k for k, _ in mc):
            dup = next(k for k, _ in grid if k in dict(mc))
            raise self.error(f"[grid] {dup}", "also in [monte_carlo]: vary a key in one of them")
        keys = [k for k, _ in grid] + [k for k, _ in mc]
        maps = tuple(parse_map(m, keys, metrics, lambda p: self.error("maps", p)) for m in self.strings("maps"))
        digest = hashlib.sha256(json.dumps([self.data, base.data], sort_keys=True, default=str).encode()).hexdigest()
        return SweepSpec(self.path, base, mode, controllers, metrics, fixed, tuple(grid), runs, seed, tuple(mc), maps,
                         digest[:16])  # fmt: skip

    def base(self) -> Document:
        raw = self.data.get("base")
        if not isinstance(raw, str) or not raw:
            raise self.error("base", "missing: a built-in scenario name or a path")
        candidate = self.path.parent / raw
        try:
            doc = load(candidate if (raw.endswith(".toml") and candidate.is_file()) else raw)
            read_run(doc), plant_config(doc), ecu_config(doc)
        except ScenarioError as exc:
            raise self.error("base", str(exc)) from None
        return doc

    def strings(self, key: str) -> list[str]:
        raw = self.data.get(key, [])
        if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
            raise self.error(key, f"expected a list of strings, got {raw!r}")
        return raw

    def names(self, key: str, known: tuple[str, ...], default: list[str]) -> tuple[str, ...]:
        raw = self.strings(key) if key in self.data else default
        if not raw:
            raise self.error(key, "must not be empty")
        for name in raw:
            if name not in known:
                raise self.error(key, f"{name!r} is not one of {', '.join(known)}")
        if len(set(raw)) != len(raw):
            raise self.error(key, "names a value twice")
        return tuple(raw)

    def flat(self, table: str, leaf: Any, skip: tuple[str, ...] = ()) -> list[tuple[str, Any]]:
        """A table's entries as (dotted key, value), nested tables walked down to leaves."""
        raw = self.data.get(table, {})
        if not isinstance(raw, dict):
            raise self.error(table, "must be a table")
        out: list[tuple[str, Any]] = []

        def walk(prefix: str, d: dict[str, Any]) -> None:
            for k, v in d.items():
                key = f"{prefix}.{k}" if prefix else k
                if prefix == "" and k in skip:
                    continue
                if leaf(v):
                    out.append((key, v))
                else:
                    walk(key, v)

        walk("", raw)
        return out

    def option(self, base: Document, where: str, key: str, value: Any) -> Value:
        """One grid value or choice option, checked on the base: a plain value or an OverrideSet."""
        if isinstance(value, dict):
            label = value.get("label")
            if not isinstance(label, str) or not label:
                raise self.error(f"{where} {key}", "an override set needs a label = \"...\"")
            sets = tuple(override(k, v) for k, v in value.items() if k != "label")
            if not sets:
                raise self.error(f"{where} {key}", f"override set {label!r} sets nothing")
            self.check(base, where, key, sets)
            return OverrideSet(label, sets)
        if key.split(".")[0] not in SECTIONS or key.split(".")[0] == "faults":
            raise self.error(f"{where} {key}", f"no scenario table [{key.split('.')[0]}] (an unknown key "
                             f"takes override sets with labels as its values)")  # fmt: skip
        self.check(base, where, key, (override(key, value),))
        return value

    def check(self, base: Document, where: str, key: str, overrides: tuple[Override, ...]) -> None:
        """Read the base with the overrides as a run would: a scenario error is the spec's."""
        try:
            doc = apply_overrides(base, overrides)
            run = read_run(doc)
            plant_config(doc), ecu_config(doc), read_faults(doc, run.period_s)
        except ScenarioError as exc:
            raise self.error(f"{where} {key}", str(exc)) from None

    def monte_carlo(self, base: Document) -> tuple[int, int, list[tuple[str, Distribution]]]:
        raw = self.data.get("monte_carlo")
        if raw is None:
            return 1, 0, []
        if not isinstance(raw, dict):
            raise self.error("monte_carlo", "must be a table")
        runs, seed = raw.get("runs"), raw.get("seed", 0)
        for name, v, lo in (("runs", runs, 1), ("seed", seed, 0)):
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise self.error(f"[monte_carlo] {name}", f"expected a whole number >= {lo}, got {v!r}")
        is_law = lambda v: isinstance(v, dict) and any(k in v for k in DISTRIBUTIONS)  # noqa: E731
        out = []
        for key, v in self.flat("monte_carlo", leaf=lambda v: not isinstance(v, dict) or is_law(v), skip=("runs", "seed")):
            out.append((key, self.law(base, key, v)))
        if not out:
            raise self.error("monte_carlo", "varies no key")
        return runs, seed, out

    def law(self, base: Document, key: str, raw: Any) -> Distribution:
        where = f"[monte_carlo] {key}"
        if not isinstance(raw, dict) or len(raw) != 1 or next(iter(raw)) not in DISTRIBUTIONS:
            raise self.error(where, f"expected {{ uniform = [lo, hi] }}, {{ normal = [mean, sd] }} or {{ choice = [...] }}, got {raw!r}")
        kind, args = next(iter(raw.items()))
        if not isinstance(args, list) or not args:
            raise self.error(where, f"{kind}: expected a non-empty list")
        if kind == "choice":
            return Distribution("choice", options=tuple(self.option(base, "[monte_carlo]", key, v) for v in args))
        if len(args) != 2:
            raise self.error(where, f"{kind}: expected two values, got {len(args)}")
        (a, ua), (b, ub) = (split_quantity(x, lambda p: self.error(where, p)) for x in args)
        if ua != ub:
            raise self.error(where, f"{kind}: both values in one unit spelling, got {ua!r} and {ub!r}")
        if kind == "uniform" and not a < b:
            raise self.error(where, f"uniform: expected lo < hi, got {args!r}")
        if kind == "normal" and not b > 0:
            raise self.error(where, f"normal: expected a standard deviation > 0, got {args[1]!r}")
        law = Distribution(kind, a, b, ua)
        for x in ((a, b) if kind == "uniform" else (a,)):  # normal's tails may fall outside: error rows
            self.check(base, "[monte_carlo]", key, (override(key, written(x, ua)),))
        return law


def split_quantity(raw: Any, error: Any) -> tuple[float, str]:
    """A bare number -> (x, ""); "<number> <unit>" -> (x, unit as spelled)."""
    if isinstance(raw, (int, float)) and not isinstance(raw, bool):
        return float(raw), ""
    if isinstance(raw, str):
        parts = raw.strip().split(None, 1)
        try:
            if len(parts) == 2:
                return float(parts[0]), parts[1]
        except ValueError:
            pass
    raise error(f"expected a number or \"<number> <unit>\", got {raw!r}")


def written(x: float, unit: str) -> Any:
    """A drawn number as a scenario file writes it (repr keeps every digit)."""
    return x if not unit else f"{x!r} {unit}"


def si_value(value: Value) -> Any:
    """A value's column entry: a quantity in SI, a number as a float, a set's label, else the value."""
    if isinstance(value, OverrideSet):
        return value.label
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        parts = value.strip().split(None, 1)
        if len(parts) == 2:
            try:
                x = float(parts[0])
            except ValueError:
                return value
            unit = "*".join(parts[1].split())
            for factors in UNITS.values():
                if unit in factors:
                    return x * factors[unit]
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True)


def si_unit(value: Value) -> str:
    """The SI unit of a value's column entry ("" for none)."""
    if isinstance(value, str):
        parts = value.strip().split(None, 1)
        if len(parts) == 2:
            unit = "*".join(parts[1].split())
            for si, factors in UNITS.items():
                if unit in factors:
                    return si
    return ""


def parse_map(text: str, keys: list[str], metrics: tuple[str, ...], error: Any) -> MapSpec:
    """``KEY1,KEY2,METRIC`` -> MapSpec, checked against the varied keys and the metrics."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 3:
        raise error(f"{text!r}: expected KEY1,KEY2,METRIC")
    x, y, m = parts
    for k in (x, y):
        if k not in keys:
            raise error(f"{text!r}: {k} is not a varied key (varied: {', '.join(keys) or 'none'})")
    if x == y:
        raise error(f"{text!r}: two different keys")
    if m not in metrics:
        raise error(f"{text!r}: {m} is not one of the sweep's metrics ({', '.join(metrics)})")
    return MapSpec(x, y, m)
