"""Running a sweep's runs: one run, a batch of runs, and the executors that spread batches.

A run is the offline core loop (``tools.sim.offline.simulate``, with the bus's scaling)
or the two bus nodes in lockstep in one process (``tools.sim.lockstep.run_lockstep``).
Anything a run raises becomes its error row; a batch lost whole (a worker that died, a
task Dask gave up on after its retries) becomes error rows for its runs. The executors
are the field's: ``concurrent.futures.ProcessPoolExecutor`` on local cores, or a Dask
distributed ``Client`` (an existing scheduler, or a ``LocalCluster``) with its own
scheduling and retries.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.context
import os
import signal
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Callable, Iterator

from scenarios.reader import Document
from tools.errors import BenchError
from tools.sweep.metrics import METRICS, RunInfo, evaluate
from tools.sweep.runs import Run, batches
from tools.sweep.spec import si_value

Row = dict[str, Any]
EXECUTORS = ("processes", "dask")
CONNECT_TIMEOUT_S = 10.0  # to reach an existing Dask scheduler


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _row(run: Run, status: str, error: str, metrics: tuple[str, ...], values: dict[str, float] | None) -> Row:
    row: Row = {"run_id": run.run_id, "status": status, "error": error, "controller": run.controller,
                "grid_point": run.grid_point, "draw": run.draw, "noise_seed": run.noise_seed}  # fmt: skip
    for key, value in run.values:
        row[key] = si_value(value)
    for m in metrics:
        row[m] = float("nan") if values is None else values[m]
    return row


def simulate_run(doc: Document, mode: str, seed: int) -> tuple[dict[str, Any], RunInfo]:
    """One run of the scenario: its trace and what the metrics need of its configuration."""
    if mode == "lockstep":
        from ecu.config import ecu_config
        from plant_emulator.config import plant_config
        from tools.sim.lockstep import run_lockstep

        pcfg, ecfg = plant_config(doc), ecu_config(doc)
        res = run_lockstep(doc, seed=seed)
        cols, stopped = res.trace(), res.plant.stopped
    else:
        from tools.sim.offline import bus_quantiser, simulate

        off = simulate(doc, quantiser=bus_quantiser(), seed=seed)
        pcfg, ecfg, cols, stopped = off.plant_cfg, off.ecu_cfg, off.columns, off.stopped
    ctrl = getattr(ecfg.core.controller, "p", None)
    info = RunInfo(stopped=stopped, period_s=pcfg.period_s, road=pcfg.road, g=pcfg.vehicle.g,
                   drag_per_mass=pcfg.vehicle.C_v / pcfg.vehicle.M_v,
                   T_max=min(getattr(ctrl, "T_max", pcfg.actuator.T_max), pcfg.actuator.T_max),
                   phi=getattr(ctrl, "phi", 0.02))  # fmt: skip
    return cols, info


def run_one(run: Run, base: Document, metrics: tuple[str, ...], mode: str) -> Row:
    """One run's row: status ok with its metrics, or error with the exception in one line."""
    try:
        cols, info = simulate_run(run.document(base), mode, run.noise_seed)
        return _row(run, "ok", "", metrics, evaluate(metrics, cols, info))
    except Exception as exc:  # any failure of one run is that run's row, never the sweep's end
        return _row(run, "error", _one_line(exc), metrics, None)


def run_batch(runs: list[Run], base: Document, metrics: tuple[str, ...], mode: str) -> list[Row]:
    """A batch's rows (one task of an executor: the per-task cost is shared by its runs)."""
    return [run_one(r, base, metrics, mode) for r in runs]


LOST = "executor: "  # the error of a run its executor lost (not the run's own failure): --resume runs it again


def lost_rows(runs: list[Run], metrics: tuple[str, ...], exc: BaseException) -> list[Row]:
    """Error rows for a batch the executor could not run."""
    return [_row(r, "error", f"{LOST}{_one_line(exc)}", metrics, None) for r in runs]


def default_workers() -> int:
    """All the cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


# What a worker imports once, in the fork server, before it forks the workers.
PRELOAD = ["tools.sweep.execute", "tools.sim.offline", "tools.sim.lockstep"]


def _worker_context() -> multiprocessing.context.BaseContext:
    """Workers forked from a fork server that imported the run's modules: each starts with
    them loaded (no import per worker) and without the parent's threads (a progress bar's,
    Dask's) or its heap of unrelated objects (pyarrow, the spec) for the garbage collector
    to walk. Where there is no fork server (not POSIX), spawn."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


def _ignore_sigint() -> None:
    """A worker leaves Ctrl-C to the sweep, which keeps the rows so far and stops; a worker
    interrupted mid-batch would turn its runs into error rows that --resume skips."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


Task = Callable[[list[Run], Document, tuple[str, ...], str], list[Row]]


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` local processes, forked from the fork server (see ``_worker_context``)."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=_worker_context(), initializer=_ignore_sigint)


def run_processes(runs: list[Run], base: Document, metrics: tuple[str, ...], mode: str,
                  workers: int, task: Task = run_batch, pool: ProcessPoolExecutor | None = None,
                  ) -> Iterator[list[Row]]:  # fmt: skip
    """Rows of each batch as it completes, on a pool of ``workers`` local processes
    (``task``: what runs a batch; the benchmark times it; ``pool``: one already started,
    which is left running, else one for these runs)."""
    own = pool is None
    ex = worker_pool(workers) if pool is None else pool
    try:
        futures = {ex.submit(task, b, base, metrics, mode): b for b in batches(runs, workers)}
        for f in as_completed(futures):
            try:
                yield f.result()
            except Exception as exc:  # a worker died (BrokenProcessPool) or the batch could not be sent
                yield lost_rows(futures[f], metrics, exc)
    finally:  # interrupted: the batches not started are dropped, not run before returning
        if own:
            ex.shutdown(wait=True, cancel_futures=True)


# A LocalCluster without a dashboard has no use for the workers' statistical profiler (a
# stack sample every 10 ms in every worker) or for ticks and monitors ten times a second; with
# Dask's defaults an idle 2-worker cluster took 9-11 % of this machine's 2 CPUs, with these 2 %.
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
}


def local_cluster(workers: int) -> Any:
    """A Dask LocalCluster of ``workers`` single-threaded processes, on loopback only, no
    dashboard (``LOCAL_CLUSTER_CONFIG``; a cluster at ``--scheduler`` keeps its own)."""
    import dask
    from distributed import LocalCluster

    with dask.config.set(LOCAL_CLUSTER_CONFIG):  # the nannies hand it to their workers
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address=None, silence_logs=40)  # fmt: skip


def run_dask(runs: list[Run], base: Document, metrics: tuple[str, ...], mode: str, workers: int,
             scheduler: str | None, retries: int, on_client: Callable[[Any], None] | None = None,
             task: Task = run_batch) -> Iterator[list[Row]]:  # fmt: skip
    """Rows of each batch as it completes, on the Dask cluster at ``scheduler`` (its workers
    must have abs-bench installed) or on a LocalCluster of ``workers`` processes."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as exc:
        raise BenchError(f"--executor dask needs dask[distributed]: {exc}") from None
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise BenchError(f"--scheduler {scheduler}: cannot connect: {_one_line(exc)}") from None
    else:
        cluster = local_cluster(workers)
        client = Client(cluster)
    try:
        if on_client is not None:
            on_client(client)
        n = workers if not scheduler else max(1, sum(client.nthreads().values()))
        parts = batches(runs, n)
        base_f = client.scatter(base, broadcast=True)
        futures = client.map(task, parts, base=base_f, metrics=metrics, mode=mode, retries=retries, pure=False)
        lookup = {f.key: b for f, b in zip(futures, parts)}
        for f in dask_completed(futures):
            try:
                yield f.result()
            except Exception as exc:  # Dask gave up on the task after its retries
                yield lost_rows(lookup[f.key], metrics, exc)
            f.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def execute(runs: list[Run], base: Document, metrics: tuple[str, ...], mode: str, *, executor: str = "processes",
            workers: int | None = None, scheduler: str | None = None, retries: int = 2,
            on_client: Callable[[Any], None] | None = None) -> Iterator[list[Row]]:  # fmt: skip
    """Rows of the runs, batch by batch as they complete, in no set order (sort by run_id)."""
    for m in metrics:
        if m not in METRICS:
            raise BenchError(f"unknown metric {m!r}")
    if not runs:
        return iter(())
    workers = workers or default_workers()
    if executor == "dask":
        return run_dask(runs, base, metrics, mode, workers, scheduler, retries, on_client)
    if executor != "processes":
        raise BenchError(f"--executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    return run_processes(runs, base, metrics, mode, workers)
