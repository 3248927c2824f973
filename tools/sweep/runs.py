"""A spec expanded into runs: controllers x grid points x Monte Carlo draws.

Run ``run_id = (controller * grid_points + grid_point) * draws + draw``. Draw i's values
and its sensor-noise seed come from ``SeedSequence(seed, spawn_key=(i, ...))``, so they
depend on the spec's seed and i only: every controller and every grid point meets the
same cars, roads and noise (paired comparisons), and every executor gives the same rows.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from ecu.config import ecu_config
from scenarios.overrides import Override, apply_overrides
from scenarios.reader import Document, ScenarioError
from tools.sweep.spec import Distribution, OverrideSet, SweepSpec, Value, override, written


@dataclass(frozen=True)
class Run:
    """One run: the base scenario with ``overrides``, a sensor-noise seed, and the varied
    keys' values as written (``values``, in the spec's key order) for its row."""

    run_id: int
    controller: str
    grid_point: int
    draw: int
    noise_seed: int
    values: tuple[tuple[str, Value], ...]
    overrides: tuple[Override, ...]

    def document(self, base: Document) -> Document:
        return apply_overrides(base, self.overrides)


def value_overrides(key: str, value: Value) -> tuple[Override, ...]:
    return value.overrides if isinstance(value, OverrideSet) else (override(key, value),)


def draw(law: Distribution, rng: np.random.Generator) -> Value:
    """One sample of a Monte Carlo key, as a scenario file writes it."""
    if law.kind == "uniform":
        return written(float(rng.uniform(law.a, law.b)), law.unit)
    if law.kind == "normal":
        return written(float(rng.normal(law.a, law.b)), law.unit)
    return law.options[int(rng.integers(len(law.options)))]


def controller_overrides(spec: SweepSpec) -> dict[str, tuple[Override, ...]]:
    """``controller.kind`` per controller. A tree whose reader knows no such key has only
    smc: then smc is the scenario as it stands (no override), and any other name keeps its
    override, which the reader refuses run by run (error rows)."""
    known = True
    try:
        ecu_config(apply_overrides(spec.base, spec.fixed + (override("controller.kind", "smc"),)))
    except ScenarioError as exc:
        known = "[controller] kind: unknown key" not in str(exc)
    return {c: () if (c == "smc" and not known) else (override("controller.kind", c),) for c in spec.controllers}


def expand(spec: SweepSpec) -> list[Run]:
    """Every run of the spec, in run_id order."""
    points = list(itertools.product(*(values for _, values in spec.grid)))
    grid_keys = [k for k, _ in spec.grid]
    draws: list[tuple[int, list[tuple[str, Value]]]] = []
    for i in range(spec.runs):
        rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(i, 0)))
        noise_seed = int(np.random.SeedSequence(spec.seed, spawn_key=(i, 1)).generate_state(1)[0])
        draws.append((noise_seed, [(k, draw(law, rng)) for k, law in spec.monte_carlo]))
    ctrl = controller_overrides(spec)
    runs = []
    for c, name in enumerate(spec.controllers):
        for g, point in enumerate(points):
            for i, (noise_seed, mc) in enumerate(draws):
                values = list(zip(grid_keys, point)) + mc
                overrides: list[Override] = list(spec.fixed)
                for key, value in values:
                    overrides.extend(value_overrides(key, value))
                overrides.extend(ctrl[name])
                run_id = (c * len(points) + g) * spec.runs + i
                runs.append(Run(run_id, name, g, i, noise_seed, tuple(values), tuple(overrides)))
    return runs


def batches(runs: list[Any], workers: int, *, share: int = 4, max_size: int = 8) -> list[list[Any]]:
    """Runs in chunks for the executors, in run order, each a 1/``share`` of the runs left
    per worker, at most ``max_size`` runs and at least one (guided self-scheduling,
    Polychronopoulos and Kuck 1987, with a smaller share): the first chunks are large (few
    tasks: a task costs the pool about a millisecond, a run 0.04-10 s) and the last ones a
    single run, so that the tail, in which the other workers wait for the last chunk, is
    about one run (with equal chunks of 3 runs a 96-run sweep on 2 workers lost a few per
    cent of its wall time there). ``max_size`` keeps the progress bar moving and lets Ctrl-C
    keep all but the last seconds."""
    out: list[list[Any]] = []
    i, per = 0, max(1, workers) * share
    while i < len(runs):
        size = max(1, min(max_size, -(-(len(runs) - i) // per)))
        out.append(runs[i : i + size])
        i += size
    return out
