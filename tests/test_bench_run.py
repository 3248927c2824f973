"""``abs-bench run`` end to end: separate processes on the python-can-remote hub."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

import dbc
from tools.analysis.trace import read_csv

CLI = [sys.executable, "-m", "tools.cli"]


def abs_bench(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def decoded_capture(path: Path) -> list[tuple[float, object]]:
    codec = dbc.get_codec()
    return [(m.timestamp, codec.decode(m.arbitration_id, m.data)) for m in can.LogReader(str(path))]


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("bench")
    sim = abs_bench("sim", "--scenario", "paper-fig5", "--out", str(base / "sim"))
    assert sim.returncode == 0, sim.stderr
    run = abs_bench("run", "--scenario", "paper-fig5", "--mode", "lockstep", "--interface", "remote", "--out", str(base / "run"))
    assert run.returncode == 0, run.stdout + run.stderr
    return base


def test_lockstep_run_gives_the_offline_trace(lockstep_run):
    a = read_csv(lockstep_run / "sim" / "trace.csv")
    b = read_csv(lockstep_run / "run" / "trace.csv")
    assert list(a) == list(b) and len(a["t_s"]) == len(b["t_s"])
    for col in a:
        np.testing.assert_allclose(b[col], a[col], atol=1e-6, rtol=0, err_msg=col)


def test_run_writes_the_same_results_as_sim(lockstep_run):
    for name in ("trace.csv", "params.json", "summary.json", "figure.png", "capture.log"):
        assert (lockstep_run / "run" / name).stat().st_size > 0
    s = json.loads((lockstep_run / "run" / "summary.json").read_text())
    assert s["transport"]["interface"] == "remote" and s["node_status"] == {"abs-plant": 0, "abs-ecu": 0}


def test_capture_decodes_every_wheel_speed_answered_once_crc_valid(lockstep_run):
    path = lockstep_run / "run" / "capture.log"
    frames = decoded_capture(path)
    assert not any(isinstance(f, dbc.Rejected) for _, f in frames)  # every CRC valid, every ID known
    ws = [f.seq for _, f in frames if isinstance(f, dbc.WheelSpeed)]
    cmds = [f.seq for _, f in frames if isinstance(f, dbc.BrakeCmd)]
    assert ws == list(range(len(ws)))  # contiguous
    assert sorted(cmds) == ws  # exactly one answer each
    # The DBC itself decodes the capture through cantools.
    db = cantools.database.load_file(str(dbc.DBC_PATH), strict=True)
    for m in list(can.LogReader(str(path)))[:200]:
        db.decode_message(m.arbitration_id, m.data)


def test_sigterm_leaves_a_complete_capture_and_summary(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([*CLI, "run", "--scenario", "paper-fig5", "--mode", "realtime", "--interface", "remote",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and "ready on" not in _text(out / "plant.txt"):
        time.sleep(0.1)
    time.sleep(1.5)  # mid-stop
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "Traceback" not in stderr
    frames = decoded_capture(out / "capture.log")  # readable to the last line
    assert sum(isinstance(f, dbc.WheelSpeed) for _, f in frames) > 100
    summary = json.loads((out / "summary.json").read_text())
    assert any("interrupted" in n for n in summary["notes"])
    assert len(read_csv(out / "trace.csv")["t_s"]) > 100
    assert not _children_alive(proc.pid)


def _text(path: Path) -> str:
    try:
        return path.read_text()
    except OSError:
        return ""


def _children_alive(pid: int) -> bool:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    return bool(out.stdout.strip())


def test_exit_status_is_nonzero_when_a_node_failed(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([*CLI, "run", "--scenario", "paper-fig5", "--mode", "realtime", "--interface", "remote",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    ecu_pid = None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and ecu_pid is None:
        r = subprocess.run(["pgrep", "-f", f"ecu.node --scenario .*{out}"], capture_output=True, text=True)
        ecu_pid = int(r.stdout.split()[0]) if r.stdout.strip() else None
        time.sleep(0.05)
    assert ecu_pid is not None
    while time.monotonic() < deadline and "ready on" not in _text(out / "plant.txt"):
        time.sleep(0.05)  # both nodes up: the run has begun
    time.sleep(1.0)
    os.kill(ecu_pid, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stdout + stderr
    assert (out / "summary.json").exists(), stdout + stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["node_status"]["abs-ecu"] == -signal.SIGKILL
    assert any("abs-ecu failed" in n for n in summary["notes"])


def test_run_refuses_socketcan_without_vcan0(tmp_path):
    if Path("/sys/class/net/vcan0").exists():
        pytest.skip("vcan0 exists here")
    r = abs_bench("run", "--scenario", "paper-fig5", "--interface", "socketcan", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "vcan0" in r.stderr
