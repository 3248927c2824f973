"""The sweep's speed, measured side by side in one process: the same runs in this process
(no executor), on 1 and 2 local worker processes, and on a 2-worker Dask LocalCluster.

Printed as runs per second and as ratios:
- parallel efficiency = rate(2 workers) / (2 rate(1 worker)), for the pool and for Dask;
- the executor's overhead per run = time on 1 worker / time in this process - 1
  (pool start, pickling, batching), and Dask's over the pool's at 2 workers;
- the runs' CPU seconds, measured inside whichever process ran each batch (less disturbed
  by other load on the machine than wall time): in a worker against in this process, and
  two workers at once against one (a bound on any executor's efficiency).

Each configuration runs ``rounds`` times, interleaved, and keeps its best time: on a
shared machine the best is the least disturbed. The machine's load (``os.getloadavg``)
is printed beside, and the cores each configuration got (its runs' CPU seconds over its
wall time), because 2 cores busy with other work cannot show a 2-core speed-up.

``python -m tools.sweep.benchmark [SPEC] [--runs N] [--out DIR]`` or
``abs-bench sweep SPEC --benchmark --out DIR`` (the spec's first runs).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

from tools.sweep.execute import local_cluster, run_batch, run_dask, run_processes
from tools.sweep.runs import Run, expand
from tools.sweep.spec import SweepSpec, load_spec

# Full stops on dry asphalt (about 2.2 s of simulated time each), cars and noise drawn.
DEFAULT_SPEC = """
base = "dry"
metrics = ["stopped", "stop_ratio", "max_lock_s_above_15kmh", "slip_rms"]
[set]
"observer.feedback" = "sliding"
[grid]
"vehicle.M_v" = ["1200 kg", "1500 kg", "1950 kg"]
[monte_carlo]
runs = 16
seed = 1
"sensor.noise_std" = { uniform = ["0 rad/s", "0.3 rad/s"] }
"""
DEFAULT_RUNS = 48


def cpu_batch(runs: list[Run], base: Any, metrics: tuple[str, ...], mode: str) -> list[dict[str, Any]]:
    """An executor's task that runs a batch and returns its CPU seconds in the process that
    ran it (less disturbed by other load on the machine than wall time)."""
    c0 = time.process_time()
    run_batch(runs, base, metrics, mode)
    return [{"cpu_s": time.process_time() - c0}]


def _wall_cpu(it: Any) -> tuple[float, float]:
    t0 = time.perf_counter()
    cpu = sum(r["cpu_s"] for rows in it for r in rows)
    return time.perf_counter() - t0, cpu


def measure(spec: SweepSpec, runs: list[Run], rounds: int = 3) -> dict[str, Any]:
    """Best wall times [s] of the runs per configuration, and the ratios."""
    base, metrics, mode = spec.base, spec.metrics, spec.mode
    def in_process() -> Any:  # a generator, so that the timer starts before the runs
        yield cpu_batch(runs, base, metrics, mode)

    configs: dict[str, Callable[[], Any]] = {
        "in-process": in_process,
        "processes x1": lambda: run_processes(runs, base, metrics, mode, 1, task=cpu_batch),
        "processes x2": lambda: run_processes(runs, base, metrics, mode, 2, task=cpu_batch),
    }
    names = [*configs, "dask x2"]
    best = {k: float("inf") for k in [*names, "dask x2 start"]}
    cpu = {k: float("inf") for k in names}

    def keep(name: str, wall_cpu: tuple[float, float]) -> None:
        best[name], cpu[name] = min(best[name], wall_cpu[0]), min(cpu[name], wall_cpu[1])

    for _ in range(rounds):
        for name, fn in configs.items():
            keep(name, _wall_cpu(fn()))
        # The cluster's start (processes spawned, the project imported) apart from its runs.
        t0 = time.perf_counter()
        cluster = local_cluster(2)
        started = time.perf_counter() - t0
        try:
            from distributed import Client

            with Client(cluster) as client:
                client.run(lambda: __import__("tools.sim.offline"))  # the workers' imports, as a warm pool has them
                best["dask x2 start"] = min(best["dask x2 start"], started)
                keep("dask x2", _wall_cpu(run_dask(runs, base, metrics, mode, 2, client.scheduler.address,
                                                   retries=0, task=cpu_batch)))  # fmt: skip
        finally:
            cluster.close()
    n = len(runs)
    rate = {k: n / v for k, v in best.items() if k != "dask x2 start"}
    return {
        "runs": n,
        "mode": mode,
        "wall_s": best,
        "runs_per_s": rate,
        "run_s": best["in-process"] / n,
        "parallel_efficiency_processes": rate["processes x2"] / (2 * rate["processes x1"]),
        "parallel_efficiency_dask": rate["dask x2"] / (2 * rate["processes x1"]),
        "overhead_per_run_processes": best["processes x1"] / best["in-process"] - 1.0,
        "dask_over_processes_x2": best["dask x2"] / best["processes x2"] - 1.0,
        "cpu_s": cpu,
        "cpu_processes_x1_over_in_process": cpu["processes x1"] / cpu["in-process"] - 1.0,
        "cpu_dask_x2_over_processes_x2": cpu["dask x2"] / cpu["processes x2"] - 1.0,
        # Two runs at once cost more CPU each than one alone (shared caches and memory, the
        # hypervisor): a bound on any executor's efficiency, 1 / (1 + this).
        "cpu_two_at_once_over_one": cpu["processes x2"] / cpu["processes x1"] - 1.0,
        "loadavg_1min": os.getloadavg()[0],
        "cpus": os.cpu_count(),
    }


def report(r: dict[str, Any]) -> str:
    lines = [f"{r['runs']} runs ({r['mode']}), one run {r['run_s'] * 1e3:.0f} ms in-process; "
             f"load average {r['loadavg_1min']:.2f} on {r['cpus']} CPUs", "",
             "| executor | wall s | runs/s | runs' CPU s | cores it got (CPU s / wall s) |",
             "|---|---|---|---|---|"]  # fmt: skip
    for k, v in r["runs_per_s"].items():
        lines.append(f"| {k} | {r['wall_s'][k]:.2f} | {v:.2f} | {r['cpu_s'][k]:.2f} | {r['cpu_s'][k] / r['wall_s'][k]:.2f} |")
    lines.append(f"| dask x2 cluster start (once a sweep) | {r['wall_s']['dask x2 start']:.2f} | | | |")
    lines += ["",
              f"parallel efficiency, processes x2 / (2 x processes x1): {r['parallel_efficiency_processes']:.3f} (target >= 0.85)",
              f"parallel efficiency, dask x2 / (2 x processes x1):      {r['parallel_efficiency_dask']:.3f}",
              f"executor overhead per run, processes x1 / in-process - 1: {r['overhead_per_run_processes']:+.3f} (target <= 0.05)",
              f"dask x2 / processes x2 - 1:                             {r['dask_over_processes_x2']:+.3f}",
              f"CPU of the runs in the workers, processes x1 / in-process - 1: {r['cpu_processes_x1_over_in_process']:+.3f}",
              f"CPU of the runs in the workers, dask x2 / processes x2 - 1:   {r['cpu_dask_x2_over_processes_x2']:+.3f}",
              f"CPU per run, two at once / one alone - 1:               {r['cpu_two_at_once_over_one']:+.3f} "
              f"(bounds the efficiency at {1 / (1 + r['cpu_two_at_once_over_one']):.3f})"]  # fmt: skip
    return "\n".join(lines)


def benchmark(spec: SweepSpec, out: Path | None, n: int = DEFAULT_RUNS, rounds: int = 3) -> int:
    """Measure the first ``n`` runs of the spec; print the table and ratios, write benchmark.json."""
    runs = expand(spec)[:n]
    r = measure(spec, runs, rounds)
    print(report(r))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "benchmark.json").write_text(json.dumps(r, indent=2) + "\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.sweep.benchmark", description=__doc__.splitlines()[0])
    p.add_argument("spec", nargs="?", type=Path, help="a sweep spec (default: full stops on dry, 48 runs)")
    p.add_argument("--runs", type=int, default=DEFAULT_RUNS, help=f"runs measured (default {DEFAULT_RUNS})")
    p.add_argument("--rounds", type=int, default=3, help="rounds of each configuration; the best counts")
    p.add_argument("--out", type=Path, help="write benchmark.json here")
    args = p.parse_args(argv)
    if args.spec is None:
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "benchmark.toml"
            path.write_text(DEFAULT_SPEC)
            spec = load_spec(path)
    else:
        spec = load_spec(args.spec)
    return benchmark(spec, args.out, args.runs, args.rounds)


if __name__ == "__main__":
    raise SystemExit(main())
