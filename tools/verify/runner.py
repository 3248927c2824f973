"""Running the catalogue: each test for each controller, over the bus in lockstep by
default (the two sans-I/O nodes handing each other CAN frames: the ECU is checked on
the bus, whichever ECU that is, as a HIL bench checks it), offline on the cores
(``offline``), or as node processes on the hub or vcan0 (``bus``: ``abs-bench run``'s
machinery, one process pair per test)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from plant_emulator.config import plant_config
from plant_emulator.plant import PlantConfig
from scenarios.overrides import load_with

from .catalogue import CatalogueTest, Verdict, catalogue

MODES = ("lockstep", "offline", "bus")


@dataclass(frozen=True)
class Result:
    test: CatalogueTest
    controller: str
    verdict: Verdict

    def as_dict(self) -> dict[str, Any]:
        v = self.verdict
        value = v.value if v.value == v.value else None  # NaN (never reached) as null
        return {"name": self.test.name, "controller": self.controller, "passed": v.passed, "value": value,
                "limit": v.limit, "unit": v.unit, "what": self.test.what}  # fmt: skip


def sets_for(test: CatalogueTest, controller: str, user_sets: Iterable[str]) -> list[str]:
    """The test's overrides, then the controller, then the user's (which win)."""
    return [*test.sets, f'controller.kind="{controller}"', *user_sets]


def trace_of(test: CatalogueTest, controller: str, mode: str, user_sets: Iterable[str] = (),
             out: Path | None = None, transport: Any = None) -> tuple[dict[str, np.ndarray], PlantConfig]:  # fmt: skip
    """Run one test for one controller; its trace and the plant's (true) configuration."""
    sets = sets_for(test, controller, user_sets)
    doc = load_with(test.scenario, sets)
    cfg = plant_config(doc)
    if mode == "offline":
        from tools.sim.offline import bus_quantiser, simulate

        return simulate(doc, quantiser=bus_quantiser()).columns, cfg
    if mode == "lockstep":
        from tools.sim.lockstep import run_lockstep

        return run_lockstep(doc).trace(), cfg
    from tools.errors import BenchError
    from tools.rig.session import run_bench

    assert out is not None and transport is not None
    res = run_bench(doc, transport, mode="lockstep", out=out / "runs" / f"{test.name}-{controller}", sets=tuple(sets))
    if res.failed:
        raise BenchError(f"{test.name} ({controller}): the bench run failed: {'; '.join(res.notes)}")
    from tools.analysis.trace import read_csv

    return read_csv(out / "runs" / f"{test.name}-{controller}" / "trace.csv"), cfg


def run_catalogue(controllers: Iterable[str], mode: str = "lockstep", user_sets: Iterable[str] = (),
                  out: Path | None = None, transport: Any = None, names: Iterable[str] | None = None,
                  progress: Any = None) -> list[Result]:  # fmt: skip
    """Every test (or those in ``names``) for every controller, in catalogue order."""
    wanted = set(names) if names is not None else None
    results = []
    sets = list(user_sets)
    for test in catalogue():
        if wanted is not None and test.name not in wanted:
            continue
        for ctl in controllers:
            trace, cfg = trace_of(test, ctl, mode, sets, out, transport)
            results.append(Result(test, ctl, test.check(trace, cfg)))
            if progress is not None:
                progress(results[-1])
    return results


def _cell(v: Verdict) -> str:
    value = "never" if v.value != v.value else f"{v.value:.3f}"
    return f"{value} {'pass' if v.passed else 'FAIL'}"


def markdown(results: list[Result]) -> str:
    """The tests as rows, the controllers as columns: each cell the figure and its verdict."""
    ctls = list(dict.fromkeys(r.controller for r in results))
    tests = list(dict.fromkeys(r.test.name for r in results))
    by = {(r.test.name, r.controller): r for r in results}
    limit = {r.test.name: r for r in results}
    lines = ["| test | limit | " + " | ".join(ctls) + " |", "|---|---|" + "---|" * len(ctls)]
    for name in tests:
        ref = limit[name].verdict
        cmp = ">=" if ref.unit == "-" else "<="
        cells = [_cell(by[(name, c)].verdict) if (name, c) in by else "" for c in ctls]
        lines.append(f"| {name} | {cmp} {ref.limit:g} {ref.unit} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write(out: Path, results: list[Result], mode: str, user_sets: Iterable[str]) -> dict[str, Any]:
    """``DIR/verify.json`` and ``DIR/verify.md``; returns the JSON document."""
    out.mkdir(parents=True, exist_ok=True)
    doc = {"passed": all(r.verdict.passed for r in results), "mode": mode, "sets": list(user_sets),
           "tests": [r.as_dict() for r in results]}  # fmt: skip
    (out / "verify.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "verify.md").write_text(markdown(results))
    return doc
