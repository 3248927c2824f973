"""Reaction-time percentiles, cycle-time statistics and thresholds of ``abs-bench latency``,
on synthetic captures whose timestamps are chosen to the microsecond."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dbc import BrakeCmd, WheelSpeed, load_database
from tests.test_capture_analysis import Event, loop, messages, without, write_capture, ws
from tools.analysis.capture_log import capture_from_messages, read_capture
from tools.cli import main
from tools.analysis.timing import Thresholds, cycle_stats, latency_report, message_cycle_stats, percentile, reaction_times

N = 1000
# reactions 1..1000 us, each once, in a shuffled order: nearest-rank p50 = 500, p90 = 900,
# p99 = 990, p99.9 = 999, max = 1000
REACTIONS_US = np.random.default_rng(7).permutation(np.arange(1, N + 1)).tolist()


@pytest.fixture(scope="module")
def db():  # noqa: ANN201 - cantools Database
    return load_database()


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_percentiles_are_the_constructed_reactions(tmp_path: Path, suffix: str, db) -> None:  # noqa: ANN001
    cap = read_capture(write_capture(tmp_path / f"capture{suffix}", loop(N, reaction_us=REACTIONS_US)))
    assert reaction_times(cap).tolist() == REACTIONS_US
    r = latency_report(cap, db).reaction
    assert (r.n, r.p50_us, r.p90_us, r.p99_us, r.p999_us, r.max_us) == (N, 500, 900, 990, 999, 1000)
    assert r.mean_us == pytest.approx(500.5)


def test_percentile_is_nearest_rank() -> None:
    x = np.array([100.0, 200.0, 300.0, 400.0])
    assert [percentile(x, q) for q in (25, 50, 51, 100)] == [100, 200, 300, 400]
    assert percentile(np.array([]), 50) is None


def test_unanswered_periods_are_counted_and_not_timed(db) -> None:  # noqa: ANN001
    events = without(without(loop(100), BrakeCmd, 40), BrakeCmd, 41)
    cap = capture_from_messages(messages(events))
    report = latency_report(cap, db)
    assert (report.pairing.unanswered, report.reaction.n) == (2, 98)


def jittered_train() -> list[Event]:
    """WheelSpeed every 1000 us but 10 periods +30 us and 10 -30 us, and one frame removed.

    Periods then: 979 x 1000, 10 x 1030, 10 x 970, 1 x 2000 (the removed frame); mean
    1001.0 us, |period - nominal| p99 (nearest rank over 1000) = 30 us, one gap > 1.5 ms.
    """
    periods = [1000] * 981 + [1030] * 10 + [970] * 10
    rng = np.random.default_rng(3)
    body = rng.permutation(periods[2:]).tolist()
    periods = [1000, 1000] + body  # the removed frame sits between two exact periods
    times = np.concatenate(([0], np.cumsum(periods))).tolist()
    del times[1]
    return [(int(t), ws(k)) for k, t in enumerate(times)]


def test_cycle_stats_of_a_jittered_train_with_a_removed_frame(db) -> None:  # noqa: ANN001
    cap = capture_from_messages(messages(jittered_train()))
    stats = cycle_stats(cap, db)["WheelSpeed"]
    assert (stats.nominal_us, stats.frames) == (1000.0, 1001)
    assert stats.mean_period_us == pytest.approx(1001.0)
    assert (stats.jitter_p99_us, stats.jitter_max_us, stats.max_period_us) == (30.0, 1000.0, 2000.0)
    assert (stats.gaps, stats.early) == (1, 0)


def test_cycle_stats_cover_the_periodic_messages_only(db) -> None:  # noqa: ANN001
    stats = cycle_stats(capture_from_messages(messages(loop(5))), db)
    nominal = {m: s.nominal_us for m, s in stats.items()}
    assert nominal == {"BrakeCmd": 1000, "WheelSpeed": 1000, "VehicleSpeedRef": 1000,
                       "EcuStatus": 10_000, "EcuDiag": 10_000, "PlantTruth": 10_000}  # fmt: skip
    assert stats["EcuStatus"].frames == 0 and stats["EcuStatus"].mean_period_us is None


def test_a_burst_is_counted_early() -> None:
    stats = message_cycle_stats(np.array([0, 1000, 1100, 2000, 3000]), 1000.0)
    assert (stats.early, stats.gaps) == (1, 0)


def test_latency_report_names_broken_thresholds(db) -> None:  # noqa: ANN001
    cap = capture_from_messages(messages(loop(N, reaction_us=REACTIONS_US)))
    assert latency_report(cap, db, Thresholds(max_p99_us=990, max_p999_us=999, max_unanswered=0)).ok
    broken = latency_report(cap, db, Thresholds(max_p99_us=989.5, max_p999_us=998)).broken
    assert broken == ("--max-p99-us 989.5: reaction p99 990 us", "--max-p999-us 998: reaction p99.9 999 us")


def test_the_command_exits_1_naming_the_broken_threshold(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_capture(tmp_path / "capture.log", loop(N, reaction_us=REACTIONS_US))
    assert main(["latency", str(path), "--max-p99-us", "2000", "--max-unanswered", "0"]) == 0
    assert main(["latency", str(path), "--max-p99-us", "500"]) == 1
    out = capsys.readouterr().out
    assert "BROKEN --max-p99-us 500: reaction p99 990 us" in out
    assert "p50 500  p90 900  p99 990  p99.9 999  max 1000" in out


def test_unanswered_and_cycle_thresholds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lossy = write_capture(tmp_path / "lossy.log", without(loop(100), BrakeCmd, 50))
    assert main(["latency", str(lossy), "--max-unanswered", "0"]) == 1
    assert "BROKEN --max-unanswered 0: 1 WheelSpeed unanswered" in capsys.readouterr().out

    jittery = write_capture(tmp_path / "jittery.log", jittered_train())
    assert main(["latency", str(jittery), "--max-jitter-p99-us", "30"]) == 0
    assert main(["latency", str(jittery), "--max-jitter-p99-us", "29", "--max-gaps", "0"]) == 1
    out = capsys.readouterr().out
    assert "BROKEN --max-jitter-p99-us 29: WheelSpeed jitter p99 30 us" in out
    assert "BROKEN --max-gaps 0: WheelSpeed 1 gaps" in out
    assert "BROKEN --max-gaps 0: EcuStatus not in the capture" in out  # a cyclic message never sent


def test_outputs_land_in_the_out_dir(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_capture(tmp_path / "capture.blf", loop(200, reaction_us=REACTIONS_US[:200]))
    assert main(["latency", str(path), "--out", str(tmp_path / "lat")]) == 0
    doc = json.loads((tmp_path / "lat" / "latency.json").read_text())
    assert doc["reaction"]["n"] == 200 and doc["ok"] is True
    assert doc["cycles"]["WheelSpeed"]["nominal_us"] == 1000
    assert (tmp_path / "lat" / "latency_hist.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["latency", str(path)]) == 0  # default: next to the capture
    assert (tmp_path / "latency.json").is_file() and (tmp_path / "latency_hist.png").is_file()


def test_no_pairs_breaks_a_percentile_threshold(db) -> None:  # noqa: ANN001
    cap = capture_from_messages(messages([(k * 1000, ws(k)) for k in range(10)]))
    report = latency_report(cap, db, Thresholds(max_p99_us=500))
    assert report.reaction.n == 0 and report.broken == ("--max-p99-us 500: no WheelSpeed -> BrakeCmd pairs to measure",)


@pytest.mark.parametrize("name, content", [
    ("missing.log", None),
    ("garbage.log", "(not a timestamp) vcan0 zz\n"),
    ("garbage.blf", "LOGG but not really a BLF file"),
    ("capture.txt2", "whatever"),
])  # fmt: skip
def test_user_mistakes_exit_2_with_one_line(tmp_path: Path, name: str, content: str | None) -> None:
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "latency", str(path)], capture_output=True,
                          text=True, cwd=Path(__file__).resolve().parents[1], timeout=120)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("abs-bench latency: error: ") and str(path) in lines[0]


def test_wheelspeed_only_capture_has_no_reactions() -> None:
    cap = capture_from_messages(messages([(0, ws(0)), (1000, ws(1))]))
    assert reaction_times(cap).size == 0
    assert isinstance(cap.track("WheelSpeed").frames[0], WheelSpeed)
