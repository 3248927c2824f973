"""The sweep's speed, measured side by side in one process: the same runs in this process
(no executor), on 1 and 2 local worker processes, and on a 2-worker Dask LocalCluster.

Printed as runs per second and as ratios:
- parallel efficiency = rate(2 workers) / (2 rate(1 worker)), for the pool and for Dask;
- the executor's overhead per run = the 1-worker pool's wall time over the wall time its
  runs took in the worker - 1: what the executor adds around the runs (submitting,
  pickling, the results' way back, idle gaps; the pool's start, once a sweep, is printed
  apart); beside it the same wall time over the runs' CPU time in the worker - 1, which
  also counts the time the worker was descheduled mid-run (the hypervisor's steal, printed
  from /proc/stat, and other processes), the same pool against the runs in this process,
  and Dask's over the pool's at 2 workers;
- the runs' CPU seconds, measured inside whichever process ran each batch (less disturbed
  by other load on the machine than wall time): in a worker against in this process, and
  two workers at once against one (a bound on any executor's efficiency).

All configurations run once a round, ``rounds`` rounds; each ratio is taken within a round
and the median over the rounds is reported (``measure``). The machine's load (``os.getloadavg``)
is printed beside, and the cores each configuration got (its runs' CPU seconds over its
wall time), because 2 cores busy with other work cannot show a 2-core speed-up.

``python -m tools.sweep.benchmark [SPEC] [--runs N] [--out DIR]`` or
``abs-bench sweep SPEC --benchmark --out DIR`` (the spec's first runs).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Callable

from tools.sweep.execute import local_cluster, run_batch, run_dask, run_processes, worker_pool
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
runs = 32
seed = 1
"sensor.noise_std" = { uniform = ["0 rad/s", "0.3 rad/s"] }
"""
DEFAULT_RUNS = 96
DEFAULT_ROUNDS = 7


def cpu_batch(runs: list[Run], base: Any, metrics: tuple[str, ...], mode: str) -> list[dict[str, Any]]:
    """An executor's task that runs a batch and returns its CPU and wall seconds in the
    process that ran it (the CPU time is less disturbed by other load on the machine)."""
    c0, t0 = time.process_time(), time.perf_counter()
    run_batch(runs, base, metrics, mode)
    return [{"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0}]


def cpu_stat() -> tuple[float, float]:
    """This machine's busy CPU time (user, nice, system, interrupts) and the hypervisor's
    steal (time the CPUs wanted and others got), summed over the CPUs [s], from Linux's
    /proc/stat (0, 0 where there is none)."""
    try:
        f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
        tick = os.sysconf("SC_CLK_TCK")
        return (f[0] + f[1] + f[2] + f[5] + f[6]) / tick, f[7] / tick
    except (OSError, IndexError, ValueError):
        return 0.0, 0.0


def _wall_cpu(it: Any) -> tuple[float, float, float, float, float]:
    """Wall seconds of the configuration, its runs' CPU and wall seconds where they ran, and
    the machine's busy CPU time and steal over it."""
    (b0, s0), t0 = cpu_stat(), time.perf_counter()
    rows = [r for batch in it for r in batch]
    wall = time.perf_counter() - t0
    b1, s1 = cpu_stat()
    return wall, sum(r["cpu_s"] for r in rows), sum(r["wall_s"] for r in rows), b1 - b0, s1 - s0


def _import_run_modules(_: int) -> None:
    __import__("tools.sim.offline")


def _warm(pool: ProcessPoolExecutor, workers: int) -> None:
    """Every worker of ``pool`` started, the run's modules imported (as in a running sweep)."""
    list(pool.map(_import_run_modules, range(4 * workers)))


def _median(xs: list[float]) -> float:
    return float(statistics.median(xs))


def measure(spec: SweepSpec, runs: list[Run], rounds: int = 5) -> dict[str, Any]:
    """Wall and CPU times [s] of the runs per configuration, per round, and the ratios.

    The targets are judged on ratios taken within a round, between configurations run one
    right after the other, and then their median over the rounds: on a shared 2-vCPU
    machine the neighbours' load drifts over seconds, and a pair measured together sees
    the same drift, where the best time of each configuration over the whole run does not
    (two runs of the same 48-run benchmark once gave 0.839 and 1.198). The order of the
    configurations is reversed every other round, so that a drift in one direction
    favours none. The pools and the cluster are started and warmed (workers forked, the
    run's modules imported) before their runs are timed: starting them happens once a
    sweep and is reported apart."""
    base, metrics, mode = spec.base, spec.metrics, spec.mode
    # This process's heap (pyarrow, Dask, the spec) stays out of the collector's walks, as
    # it is out of a worker forked from the fork server: the in-process runs are not slowed
    # by what the workers do not carry.
    gc.freeze()
    pools = {n: worker_pool(n) for n in (1, 2)}
    t0 = time.perf_counter()
    for n, pool in pools.items():
        _warm(pool, n)
    start = {"processes x1 + x2 start": time.perf_counter() - t0}
    dask_starts: list[float] = []

    def start_dask() -> tuple[Any, Any]:
        """A warm 2-worker LocalCluster and its client. Started for its own configuration
        only: an idle cluster's event loops and heartbeats take CPU from whatever else runs
        (about 2 % of this machine's 2 CPUs with ``execute.local_cluster``'s settings, 9 %
        with Dask's defaults), which a sweep, running on one executor, never pays."""
        from distributed import Client

        t0 = time.perf_counter()
        cluster = local_cluster(2)
        client = Client(cluster)
        client.run(lambda: __import__("tools.sim.offline"))  # the workers' imports, as a warm pool has them
        dask_starts.append(time.perf_counter() - t0)
        return cluster, client

    def in_process() -> Any:  # a generator, so that the timer starts before the runs
        yield cpu_batch(runs, base, metrics, mode)

    def stop_dask(cluster: Any, client: Any) -> None:
        client.close()
        cluster.close()

    running: tuple[Any, Any] | None = None
    configs: dict[str, Callable[[], Any]] = {
        "in-process": in_process,
        "processes x1": lambda: run_processes(runs, base, metrics, mode, 1, task=cpu_batch, pool=pools[1]),
        "processes x2": lambda: run_processes(runs, base, metrics, mode, 2, task=cpu_batch, pool=pools[2]),
        "dask x2": lambda: run_dask(runs, base, metrics, mode, 2, running[1].scheduler.address, retries=0, task=cpu_batch),
    }
    wall: dict[str, list[float]] = {k: [] for k in configs}
    cpu: dict[str, list[float]] = {k: [] for k in configs}
    inner: dict[str, list[float]] = {k: [] for k in configs}  # the runs' wall time where they ran
    busy: dict[str, list[float]] = {k: [] for k in configs}  # the whole machine's CPU time
    steal: dict[str, list[float]] = {k: [] for k in configs}
    try:
        for r in range(rounds):
            for name in (list(configs) if r % 2 == 0 else list(reversed(configs))):
                if name == "dask x2":
                    running = start_dask()
                w, c, i, b, st = _wall_cpu(configs[name]())
                if running is not None:
                    stop_dask(*running)
                    running = None
                busy[name].append(b)
                wall[name].append(w)
                cpu[name].append(c)
                inner[name].append(i)
                steal[name].append(st)
    finally:
        if running is not None:
            stop_dask(*running)
        for pool in pools.values():
            pool.shutdown()
        gc.unfreeze()
    per_round = {
        "parallel_efficiency_processes": [a / (2 * b) for a, b in zip(wall["processes x1"], wall["processes x2"])],
        "parallel_efficiency_dask": [a / (2 * b) for a, b in zip(wall["processes x1"], wall["dask x2"])],
        # The executor's own time per run: the pool's wall time beyond the time its worker spent
        # in the runs (submitting, pickling, the results' way back, idle gaps), over that time.
        "overhead_per_run_processes": [a / b - 1.0 for a, b in zip(wall["processes x1"], inner["processes x1"])],
        # The same wall time beyond the runs' CPU time: also the worker descheduled mid-run.
        "wall_over_cpu_processes": [a / b - 1.0 for a, b in zip(wall["processes x1"], cpu["processes x1"])],
        "steal_share_processes": [a / (2 * b) for a, b in zip(steal["processes x1"], wall["processes x1"])],
        # Where the 2-worker pool's cores went: the CPU time of everything but its runs (this
        # process, the idle 1-worker pool, the rest of the machine) and the steal, as shares
        # of the 2 CPUs over its wall time.
        "others_share_processes_x2": [(b - c) / (2 * w) for b, c, w in
                                      zip(busy["processes x2"], cpu["processes x2"], wall["processes x2"])],
        "steal_share_processes_x2": [a / (2 * b) for a, b in zip(steal["processes x2"], wall["processes x2"])],
        "processes_x1_over_in_process": [a / b - 1.0 for a, b in zip(wall["processes x1"], wall["in-process"])],
        "dask_over_processes_x2": [a / b - 1.0 for a, b in zip(wall["dask x2"], wall["processes x2"])],
        # Two runs at once cost more CPU each than one alone (shared caches and memory, the
        # hypervisor): a bound on any executor's efficiency, 1 / (1 + this).
        "cpu_two_at_once_over_one": [a / b - 1.0 for a, b in zip(cpu["processes x2"], cpu["processes x1"])],
        "cpu_processes_x1_over_in_process": [a / b - 1.0 for a, b in zip(cpu["processes x1"], cpu["in-process"])],
    }
    n = len(runs)
    best = {k: min(v) for k, v in wall.items()}
    return {
        "runs": n,
        "mode": mode,
        "rounds": rounds,
        "wall_s": best,
        "wall_s_per_round": wall,
        "cpu_s": {k: min(v) for k, v in cpu.items()},
        "cpu_s_per_round": cpu,
        "inner_wall_s_per_round": inner,
        "steal_s_per_round": steal,
        "busy_s_per_round": busy,
        "start_s": {**start, "dask x2 start": min(dask_starts)},
        "runs_per_s": {k: n / v for k, v in best.items()},
        "run_s": best["in-process"] / n,
        **{k: _median(v) for k, v in per_round.items()},
        "per_round": per_round,
        "loadavg_1min": os.getloadavg()[0],
        "cpus": os.cpu_count(),
    }


def report(r: dict[str, Any]) -> str:
    lines = [f"{r['runs']} runs ({r['mode']}) x {r['rounds']} rounds, one run {r['run_s'] * 1e3:.0f} ms in-process; "
             f"load average {r['loadavg_1min']:.2f} on {r['cpus']} CPUs", "",
             "| executor | best wall s | runs/s | runs' CPU s | cores it got (CPU s / wall s) |",
             "|---|---|---|---|---|"]  # fmt: skip
    for k, v in r["runs_per_s"].items():
        lines.append(f"| {k} | {r['wall_s'][k]:.2f} | {v:.2f} | {r['cpu_s'][k]:.2f} | {r['cpu_s'][k] / r['wall_s'][k]:.2f} |")
    for k, v in r["start_s"].items():
        lines.append(f"| {k} (once a sweep) | {v:.2f} | | | |")
    pr = r["per_round"]

    def row(key: str, label: str, fmt: str, target: str = "") -> str:
        vals = " ".join(format(x, fmt) for x in pr[key])
        return f"{label}: {format(r[key], fmt)} median of rounds [{vals}]{target}"

    lines += ["", "Ratios within each round, median over the rounds:",
              row("parallel_efficiency_processes", "parallel efficiency, processes x2 / (2 x processes x1)", ".3f",
                  " (target >= 0.85)"),
              row("parallel_efficiency_dask", "parallel efficiency, dask x2 / (2 x processes x1)", ".3f"),
              row("overhead_per_run_processes", "executor overhead per run, processes x1 wall / its runs' wall in the worker - 1",
                  "+.3f", " (target <= 0.05)"),
              row("wall_over_cpu_processes", "processes x1 wall / its runs' CPU in the worker - 1", "+.3f"),
              row("steal_share_processes", "the machine's steal over processes x1, a share of its 2 CPUs", ".3f"),
              row("processes_x1_over_in_process", "processes x1 / in-process - 1 (wall)", "+.3f"),
              row("dask_over_processes_x2", "dask x2 / processes x2 - 1", "+.3f"),
              row("cpu_processes_x1_over_in_process", "CPU of the runs, processes x1 / in-process - 1", "+.3f"),
              row("cpu_two_at_once_over_one", "CPU per run, two at once / one alone - 1", "+.3f"),
              row("others_share_processes_x2", "CPU of all but the runs over processes x2, a share of its 2 CPUs", ".3f"),
              row("steal_share_processes_x2", "the machine's steal over processes x2, a share of its 2 CPUs", ".3f")]  # fmt: skip
    return "\n".join(lines)


def benchmark(spec: SweepSpec, out: Path | None, n: int = DEFAULT_RUNS, rounds: int = DEFAULT_ROUNDS) -> int:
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
    p.add_argument("spec", nargs="?", type=Path, help="a sweep spec (default: full stops on dry, 96 runs)")
    p.add_argument("--runs", type=int, default=DEFAULT_RUNS, help=f"runs measured (default {DEFAULT_RUNS})")
    p.add_argument("--rounds", type=int, default=DEFAULT_ROUNDS,
                   help=f"rounds of all configurations (default {DEFAULT_ROUNDS}); ratios are the median over them")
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
