"""Ctrl-C, bad captures and bad input: results kept, one line, never a traceback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

import dbc
from tools.analysis.capture_log import CaptureError, check_capture, read_capture

REPO = Path(__file__).resolve().parent.parent


def abs_bench(*args: str, **kw) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=120, **kw)  # fmt: skip


def _sigint_default() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow  # two bench runs: node start-up dominates
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_ctrl_c_to_the_process_group_of_abs_bench_run_keeps_the_results(tmp_path: Path, mode: str) -> None:
    out = tmp_path / "run"
    # its own session and group, as a shell starts a foreground job; Ctrl-C goes to the whole group.
    # A foreground job gets SIGINT's default action from its shell: a suite started in the
    # background of a shell without job control inherits SIGINT ignored, and a run started
    # with it ignored keeps ignoring it (Python's convention; `(nohup make test &)` failed here).
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "run", "--scenario", "paper-fig5", "--interface",
                             "remote", "--mode", mode, "--out", str(out)], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_sigint_default)  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:  # until the plant has recorded some periods
            rec = out / "plant.f64"
            if rec.exists() and rec.stat().st_size > 8 * 30 * 200:
                break
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stdout + stderr
    summary = json.loads((out / "summary.json").read_text())
    assert "interrupted" in summary and any("interrupted" in n for n in summary["notes"])
    assert (out / "trace.csv").stat().st_size > 0 and (out / "figure.png").stat().st_size > 0
    assert len((out / "trace.csv").read_text().splitlines()) > 100


def _capture(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n")
    return path


def _good_lines(n: int = 20) -> list[str]:
    codec = dbc.get_codec()
    tx = codec.transmitter(dbc.SecOC(os.urandom(16)))
    lines = []
    for k in range(n):
        for frame in (dbc.WheelSpeed(k & 0xF, dbc.SensorStatus.OK, k, 60.0, 100.0),
                      dbc.BrakeCmd(k & 0xF, dbc.EcuMode.ABS_ACTIVE, k, 50.0, dbc.FaultFlag.NONE)):  # fmt: skip
            fid, data = tx.encode(frame)
            lines.append(f"({1000 + k * 0.001 + 0.0002 * (fid == 0xA0):.6f}) vcan0 {fid:03X}##1{data.hex().upper()}")
    return lines


def test_unparsable_capture_lines_are_skipped_and_numbered(tmp_path: Path) -> None:
    lines = _good_lines()
    lines.insert(4, "(1000.0042) vcan0 0B0#ZZ")
    lines.insert(9, "garbage")
    lines.append("(1000.5) vcan0 0B")  # truncated last line
    path = _capture(tmp_path / "c.log", lines)
    cap = read_capture(path)
    assert [n for n, _ in cap.skipped] == [5, 10, 43]
    report = check_capture(cap)
    assert report.ok and report.pairing.answered == 20
    res = abs_bench("decode", str(path), "--check")
    assert res.returncode == 0, res.stderr
    assert [ln.split(":")[2] for ln in res.stderr.splitlines()] == ["5", "10", "43"]
    assert "Traceback" not in res.stderr
    res = abs_bench("latency", str(path), "--out", str(tmp_path))
    assert res.returncode == 0 and res.stderr.count("skipped an unparsable line") == 3
    with pytest.raises(CaptureError, match=r"c.log:5: unparsable line"):
        read_capture(path, strict=True)
    res = abs_bench("decode", str(path), "--strict")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and ":5: unparsable" in res.stderr


def test_fd_remote_and_error_frames_are_their_own_classes(tmp_path: Path) -> None:
    lines = _good_lines(5)
    lines += ["(1000.9) vcan0 0B0#R", "(1000.91) vcan0 20000080#0000000000000000",
              "(1000.92) vcan0 0B0#1122334455667788"]  # remote, error, a classic frame on an FD message's ID
    report = check_capture(read_capture(_capture(tmp_path / "c.log", lines)))
    assert report.frame_classes == {"classic": 1, "fd": 10, "remote": 1, "error": 1, "format_mismatch": 1}
    assert report.rejections["WheelSpeed"] == {"WRONG_DLC": 1}


def test_fd_frames_round_trip_through_python_cans_candump_writer(tmp_path: Path) -> None:
    codec = dbc.get_codec()
    tx = codec.transmitter(dbc.SecOC(os.urandom(16)))
    path = tmp_path / "w.log"
    with can.Logger(str(path)) as log:
        for k in range(5):
            fid, data = tx.encode(dbc.WheelSpeed(k, dbc.SensorStatus.OK, k, 60.0, 100.0))
            msg = dbc.to_message(fid, data)
            msg.timestamp = 1000.0 + k * 0.001
            log(msg)
    cap = read_capture(path)
    assert cap.fd_frames == 5 and all(isinstance(d, dbc.WheelSpeed) for d in cap.decoded)


def test_impossible_end_time_and_a_refused_connection_are_one_line(tmp_path: Path) -> None:
    text = (REPO / "scenarios" / "paper-fig5.toml").read_text().replace('end_time = "5 s"', 'end_time = "1e12 s"')
    (tmp_path / "big.toml").write_text(text)
    res = abs_bench("sim", "--scenario", str(tmp_path / "big.toml"), "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and "end_time" in res.stderr
    res = abs_bench("run", "--scenario", "paper-fig5", "--interface", "remote", "--channel", "127.0.0.1:1",
                    "--out", str(tmp_path / "r"))  # fmt: skip
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "cannot open the bus remote 127.0.0.1:1" in res.stderr
    (tmp_path / "bad.key").write_text("nope\n")
    res = abs_bench("run", "--scenario", "paper-fig5", "--key-file", str(tmp_path / "bad.key"), "--out", str(tmp_path / "k"))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and "bad.key" in res.stderr
