"""abs-bench sweep: the spec, the runs, the executors, results.parquet, resume, error rows."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from tools.cli import main
from tools.cli.sweep import envelope_path
from tools.sweep import execute as ex
from plant_emulator.road import RoadProfile
from tools.analysis.metrics import limit_on_road_m
from tools.sweep.metrics import METRICS, RunInfo, evaluate, max_lock_s_above_15kmh, slip_rms
from tools.sweep.results import RESULTS
from tools.sweep.runs import Run, expand
from tools.sweep.spec import SpecError, load_spec, override

# Short stops (0.3 s of a 25 m/s stop): a run costs tens of milliseconds.
SMALL = """
base = "dry"
controllers = ["smc"]
maps = ["vehicle.M_v,actuator.tau,slip_rms"]

[set]
"run.end_time" = "0.3 s"
"observer.feedback" = "sliding"

[grid]
"vehicle.M_v" = ["1200 kg", "1950 kg"]
"actuator.tau" = ["0 ms", "10 ms"]

[monte_carlo]
runs = 2
seed = 7
"sensor.noise_std" = { uniform = ["0 rad/s", "0.5 rad/s"] }
surface = { choice = [
    { label = "wet", "tyre.surface" = "wet" },
    { label = "paper", tyre = { model = "paper", lambda_p = 0.1 }, "road.mu_peak" = 0.8 },
] }
"""


def write(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def sweep(*args: str | Path) -> int:
    return main(["sweep", *map(str, args)])


def test_spec_expands_deterministically(tmp_path):
    spec = load_spec(write(tmp_path, SMALL))
    assert spec.total_runs == 8 and spec.keys == ("vehicle.M_v", "actuator.tau", "sensor.noise_std", "surface")
    a, b = expand(spec), expand(load_spec(write(tmp_path, SMALL)))
    assert a == b and [r.run_id for r in a] == list(range(8))
    # Draw i is the same car and noise at every grid point (paired comparisons).
    assert all(r.values[2:] == a[1].values[2:] for r in a if r.draw == 1)
    assert a[0].values[2:] != a[1].values[2:]
    assert len({r.noise_seed for r in a}) == 2


def test_process_pool_and_local_cluster_give_identical_rows(tmp_path):
    spec = write(tmp_path, SMALL)
    assert sweep(spec, "--out", tmp_path / "pool", "--workers", "2") == 0
    assert sweep(spec, "--out", tmp_path / "dask", "--executor", "dask", "--workers", "2") == 0
    pool = pd.read_parquet(tmp_path / "pool" / RESULTS)
    dask = pd.read_parquet(tmp_path / "dask" / RESULTS)
    assert len(pool) == 8 and (pool["status"] == "ok").all()
    assert pool["slip_rms"].notna().all()
    pd.testing.assert_frame_equal(pool, dask)
    assert (tmp_path / "pool" / "map_vehicle.M_v__actuator.tau__slip_rms.png").stat().st_size > 0


def test_resume_runs_nothing_the_second_time(tmp_path, monkeypatch, capsys):
    spec = write(tmp_path, SMALL)
    out = tmp_path / "out"
    assert sweep(spec, "--out", out, "--workers", "1") == 0
    first = pd.read_parquet(out / RESULTS)
    ran: list[int] = []
    real = ex.execute

    def counting(runs, *a, **k):  # type: ignore[no-untyped-def]
        ran.append(len(runs))
        return real(runs, *a, **k)

    monkeypatch.setattr(ex, "execute", counting)
    assert sweep(spec, "--out", out, "--resume") == 0
    assert ran == [0] and "0 to run" in capsys.readouterr().out
    pd.testing.assert_frame_equal(first, pd.read_parquet(out / RESULTS))
    # A file that lost three rows gets exactly those three back, the same.
    pq.write_table(pq.read_table(out / RESULTS).slice(0, 5), out / RESULTS)
    assert sweep(spec, "--out", out, "--resume", "--workers", "1") == 0
    assert ran == [0, 3]
    pd.testing.assert_frame_equal(first, pd.read_parquet(out / RESULTS))


def test_results_are_never_overwritten_or_mixed(tmp_path, capsys):
    spec = write(tmp_path, SMALL)
    out = tmp_path / "out"
    assert sweep(spec, "--out", out, "--workers", "1", "--runs", "1") == 0
    capsys.readouterr()
    assert sweep(spec, "--out", out) == 2  # exists, no --resume
    assert sweep(spec, "--out", out, "--resume") == 2  # another spec (--runs counts in the hash)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "--resume" in err[0] and "another spec" in err[1]


def test_a_run_that_raises_is_an_error_row(tmp_path):
    # A normal law's tail gives negative lags: the reader refuses those runs, the rest run.
    text = SMALL.replace('"actuator.tau" = ["0 ms", "10 ms"]', "").replace(
        "runs = 2", 'runs = 6\n"actuator.tau" = { normal = ["1 ms", "5 ms"] }')
    out = tmp_path / "out"
    assert sweep(write(tmp_path, text.replace("maps = [\"vehicle.M_v,actuator.tau,slip_rms\"]", "")), "--out", out, "--workers", "2") == 0
    df = pd.read_parquet(out / RESULTS)
    negative = df["actuator.tau"] < 0
    assert negative.any() and (~negative).any()
    assert (df.loc[negative, "status"] == "error").all() and (df.loc[~negative, "status"] == "ok").all()
    assert df.loc[negative, "error"].str.contains(r"\[actuator\] tau: must be >= 0").all()
    assert df.loc[negative, "slip_rms"].isna().all() and (df.loc[~negative, "error"] == "").all()


def test_an_exception_inside_a_run_is_its_row_only(tmp_path, monkeypatch):
    spec = load_spec(write(tmp_path, SMALL))
    runs = expand(spec)[:3]
    real = ex.simulate_run

    def flaky(doc, mode, seed):  # type: ignore[no-untyped-def]
        if seed == runs[1].noise_seed:
            raise RuntimeError("solver\nblew up")
        return real(doc, mode, seed)

    monkeypatch.setattr(ex, "simulate_run", flaky)
    rows = ex.run_batch(runs, spec.base, spec.metrics, spec.mode)
    assert [r["status"] for r in rows] == ["ok", "error", "ok"]
    assert rows[1]["error"] == "RuntimeError: solver blew up" and math.isnan(rows[1]["stop_ratio"])


@pytest.mark.parametrize("edit, named", [
    (('"vehicle.M_v" = ["1200 kg"', '"vehicle.M_x" = ["1200 kg"'), "[grid] vehicle.M_x"),
    (('"vehicle.M_v" = ["1200 kg"', '"vehicle.M_v" = ["1200 kgs"'), "[grid] vehicle.M_v"),
    (("[set]", "colour = 3\n[set]"), "colour: unknown key"),
    (('{ uniform = ["0 rad/s", "0.5 rad/s"] }', '{ uniform = ["0 rad/s", "0.5 m/s"] }'), "[monte_carlo] sensor.noise_std"),
    (('{ uniform = ["0 rad/s", "0.5 rad/s"] }', '{ gauss = [0, 1] }'), "[monte_carlo] sensor.noise_std"),
    (('{ label = "wet", ', '{ '), "needs a label"),
    (('controllers = ["smc"]', 'controllers = ["smcc"]'), "controllers: 'smcc'"),
    (('"vehicle.M_v,actuator.tau,slip_rms"', '"vehicle.M_v,tyre.surface,slip_rms"'), "not a varied key"),
])  # fmt: skip
def test_a_bad_spec_is_one_line(tmp_path, capsys, edit, named):
    spec = write(tmp_path, SMALL.replace(*edit))
    assert sweep(spec, "--out", tmp_path / "out") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("abs-bench sweep: error: ") and named in err
    assert str(spec) in err and not (tmp_path / "out").exists()


def test_parquet_reads_back_with_pyarrow_and_pandas(tmp_path):
    out = tmp_path / "out"
    assert sweep(write(tmp_path, SMALL), "--out", out, "--runs", "1") == 0
    table = pq.read_table(out / RESULTS)
    spec = load_spec(write(tmp_path, SMALL), runs=1)
    assert table.column_names[:3] == ["run_id", "status", "error"] and table.column_names[-1] == "spec_hash"
    assert set(spec.keys) | set(METRICS) <= set(table.column_names)
    assert table.schema.field("vehicle.M_v").metadata[b"unit"] == b"kg"
    assert table.schema.field("actuator.tau").metadata[b"unit"] == b"s"
    assert sorted(table.column("vehicle.M_v").to_pylist()) == [1200.0, 1200.0, 1950.0, 1950.0]
    assert table.column("actuator.tau").to_pylist() == [0.0, 0.01, 0.0, 0.01]  # SI: 10 ms is 0.01 s
    df = pd.read_parquet(out / RESULTS)
    assert len(df) == 4 and df["run_id"].tolist() == [0, 1, 2, 3] and set(df["spec_hash"]) == {spec.hash}
    assert df["stop_ratio"].dtype == np.float64 and df["status"].tolist() == ["ok"] * 4
    assert (out / "summary.md").read_text().startswith("| controller |")


def test_lockstep_mode_gives_the_offline_rows(tmp_path):
    spec = load_spec(write(tmp_path, SMALL), runs=1)
    run = expand(spec)[3]
    offline = ex.run_one(run, spec.base, spec.metrics, "offline")
    lockstep = ex.run_one(run, spec.base, spec.metrics, "lockstep")
    assert offline["status"] == lockstep["status"] == "ok"
    for m in ("stopped", "slip_rms", "max_lock_s_above_15kmh"):
        assert offline[m] == pytest.approx(lockstep[m], rel=1e-9, abs=1e-12)


def test_the_envelope_spec_loads_and_expands():
    spec = load_spec(envelope_path(), runs=3)
    assert load_spec(envelope_path()).total_runs == 2000 * len(spec.controllers)
    runs = expand(spec)
    assert len(runs) == 3 * len(spec.controllers)
    assert {"vehicle.M_v", "actuator.tau", "run.period", "sensor.noise_std", "surface", "jump"} <= set(spec.keys)
    assert len(spec.maps) == 2


def info(period_s: float = 0.01) -> RunInfo:
    return RunInfo(stopped=True, period_s=period_s, road=RoadProfile(0.8), g=9.81, drag_per_mass=0.0, T_max=2500.0, phi=0.02)


def test_a_jump_draws_stop_ratio_and_epsilon_are_against_the_road_it_braked_on():
    # The envelope's dry draw with the jump to 0.2 at 1 s: against the base road's limit
    # the SMC's stop read 2.8-4 times the limit, the jump to 0.9 below 1, and epsilon the
    # 45 -> 15 km/h braking on the 0.2 road over the dry peak.
    spec = load_spec(envelope_path(), runs=1)
    sets = (*spec.fixed, override("controller.kind", "smc"), override("run.end_time", "15 s"),
            override("road.segment", [{"start": "1 s", "end": "100 s", "mu_peak": 0.2}]))  # fmt: skip
    cols, info = ex.simulate_run(Run(0, "smc", 0, 0, 1, (), sets).document(spec.base), "offline", 1)
    values = evaluate(("stopped", "stop_distance_m", "stop_ratio", "epsilon"), cols, info)
    assert values["stopped"] == 1.0
    limit = limit_on_road_m(25.0, info.road, 9.81, info.drag_per_mass)
    assert values["stop_ratio"] == pytest.approx(values["stop_distance_m"] / limit)
    assert 1.0 < values["stop_ratio"] < 1.3
    assert 0.9 < values["epsilon"] < 1.05  # over the 0.2 road's peak (drag adds ~1 %), not dry's 1.17 (0.17)


def test_lock_time_counts_the_longest_lock_above_15_kmh():
    v = np.array([20, 20, 20, 20, 20, 3, 3, 3, 3], dtype=float)
    slip = np.array([-1, -1, -0.1, -1, -0.96, -1, -1, -1, -1], dtype=float)
    t = np.arange(len(v)) * 0.01
    assert max_lock_s_above_15kmh({"t_s": t, "v_mps": v, "slip": slip}, info()) == pytest.approx(0.02)
    assert max_lock_s_above_15kmh({"t_s": t, "v_mps": v, "slip": slip * 0.5}, info()) == 0.0


def test_slip_rms_is_over_the_active_periods():
    cols = {"slip": np.array([-0.1, -0.3, -1.0]), "slip_target": np.full(3, -0.2), "mode": np.array([1, 1, 0]),
            "v_mps": np.full(3, 20.0)}
    assert slip_rms(cols, info()) == pytest.approx(0.1)
    assert math.isnan(slip_rms({**cols, "mode": np.zeros(3)}, info()))


def synthetic_table():  # type: ignore[no-untyped-def]
    import pyarrow as pa

    return pa.table({
        "controller": ["smc", "smc", "smc", "off", "off"],
        "status": ["ok", "ok", "error", "ok", "ok"],
        "vehicle.M_v": [1200.0, 1950.0, 1950.0, 1200.0, 1950.0],
        "surface": ["wet", "wet", "ice", "ice", "wet"],
        "stopped": [1.0, 0.0, math.nan, 1.0, 1.0],
        "stop_ratio": [1.1, math.nan, math.nan, 1.5, 1.3],
        "max_lock_s_above_15kmh": [0.0, 0.2, math.nan, 3.0, 2.0],
        "epsilon": [math.nan] * 5,
    })  # fmt: skip


def test_summary_per_controller_is_over_its_ok_rows():
    from tools.sweep.maps import format_summary, summary

    rows = {r["controller"]: r for r in summary(synthetic_table())}
    assert rows["smc"]["runs"] == 3 and rows["smc"]["errors"] == 1 and rows["smc"]["stopped"] == 0.5
    assert rows["smc"]["stop_ratio_worst"] == 1.1 and rows["off"]["stop_ratio_median"] == pytest.approx(1.4)
    assert rows["off"]["lock_worst_s"] == 3.0 and math.isnan(rows["off"]["epsilon_worst"])
    assert "| off | 2 | 0 | 1.000 | 1.500 | 1.400 | n/a | 3.000 |" in format_summary(list(rows.values()))


def test_heat_map_cells_hold_the_worst_run_and_count_the_missing(tmp_path):
    from tools.sweep.maps import cells, heat_map
    from tools.sweep.spec import MapSpec

    m = MapSpec("vehicle.M_v", "surface", "stop_ratio")
    grid, missing, xl, yl = cells(synthetic_table(), m, "smc")
    assert xl == ["1200", "1950"] and yl == ["ice", "wet"]
    assert grid[1, 0] == 1.1 and np.isnan(grid[1, 1]) and missing[1, 1] == 1 and missing.sum() == 1
    assert heat_map(synthetic_table(), m, tmp_path / "m.png").stat().st_size > 0


def test_an_existing_dask_scheduler_runs_the_sweep(tmp_path):
    from distributed import LocalCluster

    spec = write(tmp_path, SMALL)
    assert sweep(spec, "--out", tmp_path / "pool", "--workers", "1", "--runs", "1") == 0
    with LocalCluster(n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address=None) as cluster:
        assert sweep(spec, "--out", tmp_path / "dask", "--executor", "dask", "--scheduler",
                     cluster.scheduler_address, "--runs", "1") == 0  # fmt: skip
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "pool" / RESULTS), pd.read_parquet(tmp_path / "dask" / RESULTS))


def test_an_unreachable_scheduler_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(ex, "CONNECT_TIMEOUT_S", 1.0)
    assert sweep(write(tmp_path, SMALL), "--out", tmp_path / "o", "--executor", "dask",
                 "--scheduler", "tcp://127.0.0.1:9", "--runs", "1") == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot connect" in err


def dying_batch(runs, base, metrics, mode):  # type: ignore[no-untyped-def]
    """A task whose worker dies on the batch holding run 1 (as an OOM kill would)."""
    import os

    if any(r.run_id == 1 for r in runs):
        os._exit(3)
    return ex.run_batch(runs, base, metrics, mode)


def test_a_dead_worker_gives_error_rows_and_resume_runs_them_again(tmp_path, monkeypatch):
    spec = load_spec(write(tmp_path, SMALL), runs=1)
    runs = expand(spec)
    rows = [r for batch in ex.run_processes(runs, spec.base, spec.metrics, spec.mode, 1, task=dying_batch) for r in batch]
    assert sorted(r["run_id"] for r in rows) == [0, 1, 2, 3]
    lost = [r for r in rows if r["status"] == "error"]
    assert lost and all(r["error"].startswith(ex.LOST) for r in lost) and 1 in {r["run_id"] for r in lost}
    # Such rows are run again by --resume; a run's own error is not.
    out = tmp_path / "out"
    assert sweep(tmp_path / "spec.toml", "--out", out, "--runs", "1", "--workers", "1") == 0
    table = pq.read_table(out / RESULTS).to_pandas()
    table.loc[[1, 2], "status"] = "error"
    table.loc[1, "error"] = ex.LOST + "BrokenProcessPool: gone"
    table.loc[2, "error"] = "ScenarioError: kept"
    import pyarrow as pa

    pq.write_table(pa.Table.from_pandas(table, schema=pq.read_schema(out / RESULTS), preserve_index=False), out / RESULTS)
    ran: list[list[int]] = []
    real = ex.execute
    monkeypatch.setattr(ex, "execute", lambda r, *a, **k: (ran.append([x.run_id for x in r]), real(r, *a, **k))[1])
    assert sweep(tmp_path / "spec.toml", "--out", out, "--runs", "1", "--resume", "--workers", "1") == 0
    after = pd.read_parquet(out / RESULTS)
    assert ran == [[1]] and after.loc[1, "status"] == "ok" and after.loc[2, "error"] == "ScenarioError: kept"


@pytest.mark.parametrize("n,workers", [(0, 2), (1, 2), (7, 1), (96, 2), (2000, 2), (10_000, 8)])
def test_batches_cover_the_runs_in_order_shrinking_to_single_runs(n, workers):
    from tools.sweep.runs import batches

    parts = batches(list(range(n)), workers)
    assert [r for b in parts for r in b] == list(range(n))
    sizes = [len(b) for b in parts]
    assert all(1 <= s <= 8 for s in sizes) and sizes == sorted(sizes, reverse=True)
    if n >= 8 * workers:  # the tail: the last chunk of every worker is a single run
        assert sizes[-workers:] == [1] * workers and sizes[0] == 8


def test_the_benchmark_pairs_its_ratios_within_rounds(tmp_path):
    """The plumbing of ``tools.sweep.benchmark`` (its figures are for the benchmark itself):
    every configuration timed once a round, each ratio per round, the reported one their median."""
    from tools.sweep.benchmark import measure, report

    spec = load_spec(write(tmp_path, SMALL), runs=1)
    r = measure(spec, expand(spec)[:2], rounds=3)
    assert set(r["wall_s_per_round"]) == {"in-process", "processes x1", "processes x2", "dask x2"}
    assert all(len(v) == 3 and min(v) > 0 for v in r["wall_s_per_round"].values())
    for key in ("parallel_efficiency_processes", "overhead_per_run_processes", "parallel_efficiency_dask"):
        assert len(r["per_round"][key]) == 3 and r[key] == sorted(r["per_round"][key])[1]
    # The overhead is the pool's wall time beyond its worker's time in the runs, which lies inside it.
    w, inner = r["wall_s_per_round"]["processes x1"], r["inner_wall_s_per_round"]["processes x1"]
    assert all(0 < i < x for i, x in zip(inner, w))
    assert r["per_round"]["overhead_per_run_processes"] == [x / i - 1.0 for x, i in zip(w, inner)]
    assert "target >= 0.85" in report(r)
