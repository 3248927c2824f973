"""``abs-bench sweep``: many runs over a spec's grid and Monte Carlo draws, per controller,
on local processes or a Dask cluster; results.parquet, a summary table and heat maps."""

from __future__ import annotations

import argparse
import json
import sys
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tools.errors import BenchError

if TYPE_CHECKING:
    from tools.sweep.spec import MapSpec, SweepSpec

ENVELOPE = "envelope.toml"


def envelope_path() -> Path:
    """The shipped robustness-envelope spec (package data of tools.sweep)."""
    return Path(str(resources.files("tools.sweep") / ENVELOPE))


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a sweep spec (grid x Monte Carlo x controllers) on all cores or Dask",
                       description="Run every run of a sweep spec and write DIR/results.parquet, summary.md, "
                                   "summary.json and the heat maps (PNG).")  # fmt: skip
    p.add_argument("spec", nargs="?", type=Path, help="the sweep spec (TOML); or --envelope")
    p.add_argument("--envelope", action="store_true", help=f"the shipped robustness envelope ({ENVELOPE})")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--workers", type=int, help="local processes or LocalCluster workers (default: all cores)")
    p.add_argument("--executor", choices=("processes", "dask"), default="processes",
                   help="local process pool (default) or Dask distributed")  # fmt: skip
    p.add_argument("--scheduler", help="dask: the scheduler's address (default: a LocalCluster on this machine)")
    p.add_argument("--retries", type=int, default=2, help="dask: retries of a task whose worker was lost (default 2)")
    p.add_argument("--resume", action="store_true", help="keep DIR/results.parquet and run only the runs not in it")
    p.add_argument("--mode", choices=("offline", "lockstep"), help="replaces the spec's mode")
    p.add_argument("--runs", type=int, help="replaces [monte_carlo] runs (a smaller sweep of the same spec)")
    p.add_argument("--map", action="append", default=[], metavar="KEY1,KEY2,METRIC",
                   help="a heat map of two varied keys against a metric (repeatable; adds to the spec's maps)")  # fmt: skip
    p.add_argument("--benchmark", action="store_true",
                   help="measure runs/s on 1 and 2 local workers and a 2-worker LocalCluster instead of sweeping")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tools.sweep.spec import load_spec, parse_map

    if args.envelope == (args.spec is not None):
        raise BenchError("give a spec file or --envelope (one of them)")
    if args.workers is not None and args.workers < 1:
        raise BenchError(f"--workers must be >= 1, got {args.workers}")
    if args.retries < 0:
        raise BenchError(f"--retries must be >= 0, got {args.retries}")
    if args.scheduler and args.executor != "dask":
        raise BenchError("--scheduler needs --executor dask")
    spec = load_spec(envelope_path() if args.envelope else args.spec, runs=args.runs, mode=args.mode)
    maps = list(spec.maps)
    for text in args.map:
        m = parse_map(text, list(spec.keys), spec.metrics, lambda p: BenchError(f"--map {p}"))
        if m not in maps:
            maps.append(m)
    if args.benchmark:
        from tools.sweep.benchmark import benchmark

        return benchmark(spec, args.out)
    return sweep(spec, args, maps)


def sweep(spec: SweepSpec, args: argparse.Namespace, maps: list[MapSpec]) -> int:
    """Run the spec's runs not yet in DIR, write the results, print the summary, draw the maps."""
    from tqdm import tqdm

    from tools.analysis.summary import clean
    import pyarrow.compute as pc

    from tools.sweep.execute import LOST, default_workers, execute
    from tools.sweep.maps import format_summary, heat_map, map_file, summary
    from tools.sweep.results import RESULTS, ResultsWriter, read_existing
    from tools.sweep.runs import expand

    out: Path = args.out
    if (out / RESULTS).exists() and not args.resume:
        raise BenchError(f"{out / RESULTS} exists: --resume to continue it, or another --out")
    existing = read_existing(out, spec) if args.resume else None
    if existing is not None:  # runs an executor lost (a worker died) are run again; a run's own error is kept
        lost = pc.starts_with(existing.column("error"), LOST)
        existing = existing.filter(pc.invert(lost))
    done = set(existing.column("run_id").to_pylist()) if existing is not None else set()
    runs = expand(spec)
    todo = [r for r in runs if r.run_id not in done]
    workers = args.workers or default_workers()
    where = f"{args.scheduler or 'a LocalCluster'}" if args.executor == "dask" else "local processes"
    print(f"abs-bench sweep: {spec.path.name} (hash {spec.hash}): {len(runs)} runs, {len(runs) - len(todo)} already "
          f"in {RESULTS}, {len(todo)} to run in {spec.mode} mode on {where} ({workers} workers)", flush=True)  # fmt: skip

    def dashboard(client: Any) -> None:
        if args.scheduler and client.dashboard_link:
            print(f"abs-bench sweep: Dask dashboard {client.dashboard_link}", flush=True)

    writer = ResultsWriter(out, spec, existing)
    try:
        with tqdm(total=len(todo), unit="run", disable=None, file=sys.stderr, dynamic_ncols=True) as bar:
            for rows in execute(todo, spec.base, spec.metrics, spec.mode, executor=args.executor, workers=workers,
                                scheduler=args.scheduler, retries=args.retries, on_client=dashboard):  # fmt: skip
                writer.add(rows)
                bar.update(len(rows))
    finally:
        table = writer.write()  # what ran is kept, whatever stopped the sweep
    errors = sum(1 for s in table.column("status").to_pylist() if s != "ok")
    rows = summary(table)
    text = format_summary(rows)
    (out / "summary.md").write_text(text + "\n")
    (out / "summary.json").write_text(json.dumps(clean({"spec_hash": spec.hash, "controllers": rows}), indent=2) + "\n")
    print(text)
    for m in maps:
        print(f"heat map: {heat_map(table, m, out / map_file(m))}")
    print(f"abs-bench sweep: {table.num_rows} rows ({errors} errors) in {out / RESULTS}")
    return 0
