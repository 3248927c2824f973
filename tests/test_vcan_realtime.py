"""Real time on vcan0: the README's three-terminal path, timed by the wall clock.

``abs-ecu`` first, then ``candump -L vcan0`` (to /dev/shm, moved at the end: a capture over
the guest's 9p loses frames), then ``abs-plant --mode realtime``, which starts at once; when
the plant has ended the stop, Ctrl-C (SIGINT) ends the ECU, as in a terminal. Both nodes
share a fresh SecOC key and record every period. The dry stop (Burckhardt dry, state
feedback, 25 m/s), one test per ECU period:

* 10 ms, a production period, one run judged twice: the stop completes with the true slip
  on its target (an expected failure only where the plant cannot keep its clock in most
  periods: the machine, not the bench); and nearly every period applies a command of its
  own (an expected failure for now: in the TCG guest the plant's last 0.3 s, below 4 m/s,
  need 58-317 RK4 substeps a period, more than 10 ms of Python there; see the README);
* 1 ms, which the Python nodes cannot hold in the TCG guest (12-30x slower there): no
  command older than the plant's ``MAX_CMD_AGE_PERIODS`` is applied (its record's
  ``cmd_age_periods``, each checked against a BrakeCmd in the capture), and every answer
  the capture shows later than a period is in the ECU's late count, with DEADLINE_MISS
  set by both nodes.

Each test writes its figures to ``figures.json`` in its ``tmp_path`` (``run/``, with the
records and the capture). Short runs: a Python process takes 10-60 s to start in the guest.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest

import dbc
from plant_emulator.bus_node import MAX_CMD_AGE_PERIODS
from scenarios.common import read_run
from scenarios.overrides import load_with
from tests.test_vcan import CHANNEL, Node, cleanup, command
from tools.analysis.capture_log import Capture, pair_answers, read_capture
from tools.analysis.join import join
from tools.analysis.summary import SETTLE_TOLERANCE, TRACKING_MIN_SPEED_MPS, summarise
from tools.benchmark.sniffer import open_sniffer
from tools.rig.transport import Transport

pytestmark = pytest.mark.vcan

SCENARIO = "dry"
SLIP_TOL = 0.005  # true slip vs target, rms once settled and held (RealtimeRun.slip_once_held)
START_S = 0.2  # the 10 ms run is judged after this (the nodes' first periods carry one-off costs)
BEHIND_MAX = 0.5  # the plant a whole period behind its clock in more periods than this: the machine cannot run it
HOLD_PERIODS = 10  # settled: within SETTLE_TOLERANCE of the target for this many periods in a row
LATE_SLACK_US = 200.0  # the capture's and the ECU's clocks read a frame's times a few us apart
SHM = Path("/dev/shm")


@dataclass(frozen=True)
class RealtimeRun:
    """What one three-terminal run leaves: statuses, outputs, records, capture, summary."""

    dir: Path
    period_s: float
    ecu_status: int
    plant_status: int
    ecu_text: str
    plant_text: str
    plant: dict[str, np.ndarray]
    plant_meta: dict[str, Any]
    ecu: dict[str, np.ndarray]
    ecu_meta: dict[str, Any]
    capture: Capture
    summary: dict[str, Any]
    cols: dict[str, np.ndarray]  # the joined trace the summary was made from

    def slip_once_held(self) -> dict[str, Any]:
        """True slip against target once it has stayed within ``SETTLE_TOLERANCE`` for
        ``HOLD_PERIODS`` in a row (the usual settling time), down to the summary's tracking
        speed: the settled time [s], the error's rms and max. summary.json settles at the
        first sample within the band, which in the guest can be one sample of the start's
        transient (the nodes' first periods are slow; the ECU starts in fallback, releases
        a locked wheel and swings through the band): that would judge the 10 ms
        controller's approach (about 0.9 s from there) as tracking error."""
        c = self.cols
        t, v = c["t_s"], c["v_mps"]
        err = np.abs(c["slip"] - c["slip_target"])
        inside = np.nan_to_num(err, nan=np.inf) <= SETTLE_TOLERANCE
        runs = np.convolve(inside.astype(int), np.ones(HOLD_PERIODS, dtype=int), mode="valid") == HOLD_PERIODS
        if not runs.any():
            return {"settled_s": None, "rms": None, "max": None}
        i = int(np.argmax(runs))
        keep = (np.arange(len(t)) >= i) & (v >= TRACKING_MIN_SPEED_MPS) & np.isfinite(err)
        e = err[keep]
        return {"settled_s": float(t[i]), "rms": float(np.sqrt(np.mean(e * e))), "max": float(e.max())}

    def figures(self) -> dict[str, Any]:
        """The run's numbers, as the README quotes them."""
        s, p, e = self.summary, self.plant_meta, self.ecu_meta
        return {"period_ms": self.period_s * 1e3, "stopped": p["stopped"], "end_time_s": s["end_time_s"],
                "v_end_mps": s["v_end_mps"], "slip_error_rms": s["slip_error_rms"], "slip_error_max": s["slip_error_max"],
                "settling_time_s": s["settling_time_s"], "plant": {k: p[k] for k in
                ("periods", "lost", "late", "stale", "late_periods", "fallback_periods", "fault_flags")},
                "ecu": {k: e[k] for k in ("handled", "late_periods", "stale_dropped", "timeouts", "rejections")},
                "capture": self.timing(), "slip_once_held": self.slip_once_held()}  # fmt: skip

    def timing(self) -> dict[str, Any]:
        """From the capture: WheelSpeed's mean period and the ECU's reaction percentiles [ms]."""
        ws = self.capture.track("WheelSpeed").t_s
        r = pair_answers(self.capture).reaction_us / 1e3
        pct = [float(np.percentile(r, q)) for q in (50, 99)] if len(r) else [None, None]
        return {"wheel_speed_frames": len(ws), "wall_s": float(ws[-1] - ws[0]) if len(ws) else None,
                "mean_period_ms": float(np.diff(ws).mean() * 1e3) if len(ws) > 1 else None,
                "reaction_p50_ms": pct[0], "reaction_p99_ms": pct[1], "answered": len(r)}  # fmt: skip


def run_realtime(out: Path, period: str, end_time: str | None = None,
                 transport: Transport = Transport("socketcan", CHANNEL, "vcan0")) -> RealtimeRun:  # fmt: skip
    """The three-terminal run of ``SCENARIO`` at ``period`` (and ``end_time``), files in ``out``."""
    sets = [f'run.period="{period}"', *([f'run.end_time="{end_time}"'] if end_time else [])]
    doc = load_with(SCENARIO, sets)
    key = out / "bench.key"
    dbc.keygen(key)
    bus = ["--scenario", SCENARIO, *(a for s in sets for a in ("--set", s)), "--interface", transport.interface,
           "--channel", transport.channel, "--key-file", str(key)]  # fmt: skip
    ecu = Node.start("abs-ecu", [*command("abs-ecu", "ecu.node"), *bus, "--record", str(out / "ecu.f64")],
                     out / "ecu.txt")  # fmt: skip
    with cleanup([ecu]):
        ecu.wait_ready()
        sniffer = open_sniffer(out / "capture.log", transport)
        try:
            plant = Node.start("abs-plant", [*command("abs-plant", "plant_emulator.node"), *bus, "--mode", "realtime",
                                             "--record", str(out / "plant.f64")], out / "plant.txt")  # fmt: skip
            with cleanup([plant]):
                plant_status = plant.wait()
            ecu.proc.send_signal(signal.SIGINT)  # Ctrl-C in the ECU's terminal
            ecu_status = ecu.wait(120.0)
        finally:
            sniffer.stop()
    plant_rec, plant_meta = dbc.read_record(out / "plant.f64")
    ecu_rec, ecu_meta = dbc.read_record(out / "ecu.f64")
    cols = join(plant_rec, ecu_rec)
    # A period the ECU left unanswered (a stale WheelSpeed dropped) has no row of its own; the
    # target and s it worked to are the last answer's, as the plant applied its request.
    for name in ("slip_target", "s"):
        cols[name] = _ffill(cols[name])
    from plant_emulator.config import plant_config
    from ecu.config import ecu_config

    pcfg, ctrl = plant_config(doc), ecu_config(doc).core.controller.p
    summary = summarise(cols, period_s=pcfg.period_s, phi=ctrl.phi, road=pcfg.road, g=pcfg.vehicle.g,
                        T_max=min(ctrl.T_max, pcfg.actuator.T_max), stopped=bool(plant_meta["stopped"]),
                        drag_per_mass=pcfg.vehicle.C_v / pcfg.vehicle.M_v)  # fmt: skip
    return RealtimeRun(out, read_run(doc).period_s, ecu_status, plant_status, ecu.text(), plant.text(), plant_rec,
                       plant_meta, ecu_rec, ecu_meta, read_capture(out / "capture.log"), summary, cols)  # fmt: skip


def _ffill(x: np.ndarray) -> np.ndarray:
    """NaNs replaced by the last value before them (leading NaNs stay)."""
    ok = np.isfinite(x)
    if not ok.any():
        return x
    idx = np.where(ok, np.arange(len(x)), 0)
    np.maximum.accumulate(idx, out=idx)
    out = x[idx]
    out[: int(np.argmax(ok))] = np.nan
    return out


@contextlib.contextmanager
def shm_dir(dest: Path) -> Iterator[Path]:
    """A folder in the guest's memory (/dev/shm) for the nodes' records, copied to ``dest`` at the end."""
    base = Path(tempfile.mkdtemp(prefix="abs-bench-rt-", dir=SHM)) if SHM.is_dir() and os.access(SHM, os.W_OK) else dest
    try:
        yield base
    finally:
        if base != dest:
            shutil.copytree(base, dest / "run", dirs_exist_ok=True)
            shutil.rmtree(base, ignore_errors=True)


@pytest.fixture
def run_dir(tmp_path: Path) -> Iterator[Path]:
    with shm_dir(tmp_path) as d:
        yield d


def _report(run: RealtimeRun) -> None:
    # A file, not a print: pytest's capture keeps an unlinked temporary file in /tmp, which
    # in the guest is the host's over 9p, where truncating such a file fails (ENOENT).
    (run.dir / "figures.json").write_text(json.dumps(run.figures(), indent=2) + "\n")


def _ended_cleanly(run: RealtimeRun) -> None:
    assert run.plant_status == 0 and "Traceback" not in run.plant_text, run.plant_text[-2000:]
    assert run.ecu_status == 0 and "Traceback" not in run.ecu_text, run.ecu_text[-2000:]
    assert run.plant_meta["authenticated"] and run.ecu_meta["authenticated"]


@pytest.fixture(scope="module")
def run_10_ms(tmp_path_factory: pytest.TempPathFactory):
    """The 10 ms run, once for the two tests that judge it (a run costs a minute or more in the guest)."""
    with shm_dir(tmp_path_factory.mktemp("rt10")) as out:
        run = run_realtime(out, "10 ms")
        _report(run)
        yield run


def _machine_holds_the_plant(run: RealtimeRun) -> None:
    """An expected failure, with the figures, where the plant itself cannot keep its clock (a
    whole period behind in more than ``BEHIND_MAX`` of the periods: then no ECU can answer in
    time, and the run measures the machine, not the bench: e.g. the guest beside other jobs)."""
    p, s = run.plant_meta, run.summary
    if p["late_periods"] > BEHIND_MAX * p["periods"]:
        t = run.timing()
        pytest.xfail(f"the plant could not hold {run.period_s * 1e3:g} ms here: a whole period behind its clock in "
                     f"{p['late_periods']} of {p['periods']} periods, WheelSpeed every {t['mean_period_ms']:.1f} ms "
                     f"on average, ECU reaction p50 {t['reaction_p50_ms']:.1f} ms; slip error rms "
                     f"{s['slip_error_rms']}, stop in {s['end_time_s']:.2f} s")  # fmt: skip


def test_at_10_ms_the_stop_completes_with_the_slip_on_target(run_10_ms: RealtimeRun) -> None:
    run = run_10_ms
    _ended_cleanly(run)
    _machine_holds_the_plant(run)
    s = run.summary
    assert run.plant_meta["stopped"] and s["v_end_mps"] < 0.6, s
    held = run.slip_once_held()
    assert held["settled_s"] is not None and held["rms"] <= SLIP_TOL, (held, s)


@pytest.mark.xfail(strict=False, reason="not held yet: in the TCG guest the plant's last 0.3 s (below 4 m/s, up to 317 "
                   "RK4 substeps a period) take more than 10 ms a period; XPASS when it holds")
def test_at_10_ms_nearly_every_period_applies_a_command_of_its_own(run_10_ms: RealtimeRun) -> None:
    """A production period is one the nodes hold: past their first periods (one-off costs: the
    first frames through a fresh socket, the first fault written to the record) every period
    applies an ECU command, and nearly every one came in its own period."""
    run = run_10_ms
    _ended_cleanly(run)
    plant = run.plant
    after = plant["t_s"] >= START_S
    assert np.isfinite(plant["cmd_age_periods"][after]).all(), "the plant fell back to the driver's demand"
    missed = (plant["cmd_received"] == 0) | (plant["cmd_late"] == 1)
    assert missed[after].mean() <= 0.02, (int(missed[after].sum()), run.plant_meta)


def test_at_1_ms_no_stale_command_is_applied_and_every_late_period_is_counted(run_dir: Path) -> None:
    run = run_realtime(run_dir, "1 ms", "3 s")
    _report(run)
    check_degrades_safely(run)


def check_degrades_safely(run: RealtimeRun) -> None:
    """The 1 ms run's assertions (they hold on any machine, overloaded or not)."""
    _ended_cleanly(run)
    plant, p, e, cap = run.plant, run.plant_meta, run.ecu_meta, run.capture
    assert p["max_cmd_age_periods"] == MAX_CMD_AGE_PERIODS
    n = len(plant["seq"])
    assert p["periods"] == n and p["late"] == int(plant["cmd_late"].sum())
    assert p["lost"] == int(np.count_nonzero((plant["cmd_received"] == 0) & (plant["cmd_late"] == 0)))

    # No applied request answers a period more than MAX_CMD_AGE_PERIODS back, and each age is
    # real: a BrakeCmd with that seq and that torque is in the capture.
    age = plant["cmd_age_periods"]
    held = np.isfinite(age)
    assert np.all(age[held] <= MAX_CMD_AGE_PERIODS) and np.all(age[held] >= 0), np.unique(age[held])
    torques: dict[int, set[float]] = {}
    for cmd in cap.track("BrakeCmd").frames:
        torques.setdefault(cmd.seq, set()).add(cmd.brake_torque_req)
    for seq, a, req in zip(plant["seq"][held], age[held], plant["brake_torque_cmd_nm"][held]):
        answered = (int(seq) - int(a)) % dbc.SEQ_MODULO
        assert any(math.isclose(req, t, abs_tol=1e-9) for t in torques.get(answered, ())), (int(seq), a, req)
    # Without a fresh command, after the first: the driver's demand, never an old request.
    first = int(np.argmax(held)) if held.any() else n
    demand = ~held[first:]
    np.testing.assert_allclose(plant["brake_torque_cmd_nm"][first:][demand], plant["brake_demand_nm"][first:][demand])
    assert ("DEADLINE_MISS" in p["fault_flags"]) == bool(p["late_periods"] or p["stale"]), p

    # Every answer the capture shows later than a period is one the ECU counted late (its
    # clock measures from the WheelSpeed's freshness, the plant's planned send time, so it
    # sees at least the capture's delay).
    reaction = pair_answers(cap).reaction_us
    late_seen = int(np.count_nonzero(reaction > run.period_s * 1e6 + LATE_SLACK_US))
    assert late_seen <= e["late_periods"] <= e["handled"], (late_seen, e)
    if e["late_periods"]:
        flags = cap.track("BrakeCmd").field("ecu_fault_flags").astype(np.int64)
        assert np.any(flags & int(dbc.FaultFlag.DEADLINE_MISS)), "no BrakeCmd says DEADLINE_MISS"
        diag = cap.track("EcuDiag").field("late_periods")
        assert diag.size and diag.max() > 0, "EcuDiag.LatePeriods stayed 0"
