"""Reading captures written by python-can's writers, and the contract check on them:
CRC, seq contiguity (with wraps), one BrakeCmd per WheelSpeed; plus the decode and plot
commands, and the same files through cantools and can-utils.

Every capture here is synthetic, with timestamps chosen exactly (integer microseconds),
so the checks compare with what was constructed, never with machine timings.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import (DBC_PATH, BrakeCmd, EcuMode, EcuStatus, FaultFlag, PlantTruth, SensorStatus, WheelSpeed,
                 get_codec, to_message)  # fmt: skip
from tools.analysis.capture_log import (CaptureError, capture_from_messages, check_capture, pair_answers,
                                    read_capture)  # fmt: skip
from tools.cli import main

T0_S = 1_700_000_000.0  # absolute, as a socket's receive time is
Event = tuple[int, object]  # (time [us] after T0, frame | (id, payload) | can.Message)


# --- building captures --------------------------------------------------------------------


def ws(seq: int, w: float = 80.0) -> WheelSpeed:
    return WheelSpeed(seq & 0xF, SensorStatus.OK, seq, w, 1000.0)


def bc(seq: int, torque: float = 500.0) -> BrakeCmd:
    return BrakeCmd(seq & 0xF, EcuMode.ABS_ACTIVE, seq, torque, FaultFlag.NONE)


def message(t_us: int, item: object) -> can.Message:
    """A received message at T0 + t_us, from a frame, an (id, payload) pair or a Message."""
    if isinstance(item, can.Message):
        m = item
    elif isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], int):
        m = can.Message(arbitration_id=item[0], data=item[1], is_extended_id=False,
                        is_fd=len(item[1]) > 8)  # DLC = len(payload); the secured messages are FD
    else:
        m = to_message(*get_codec().encode(item))  # type: ignore[arg-type]
    m.timestamp = T0_S + t_us * 1e-6
    m.channel = "vcan0"
    return m


def loop(n: int, first_seq: int = 0, period_us: int = 1000, reaction_us: Iterable[int] | int = 150) -> list[Event]:
    """n control periods: WheelSpeed at k * period, its BrakeCmd reaction_us later."""
    reactions = [reaction_us] * n if isinstance(reaction_us, int) else list(reaction_us)
    events: list[Event] = []
    for k in range(n):
        seq = (first_seq + k) & 0xFFFF
        events.append((k * period_us, ws(seq)))
        events.append((k * period_us + reactions[k], bc(seq)))
    return events


def without(events: list[Event], kind: type, seq: int) -> list[Event]:
    """The events minus the frames of ``kind`` with ``seq``."""
    return [e for e in events if not (isinstance(e[1], kind) and e[1].seq == seq)]  # type: ignore[attr-defined]


def flipped(events: list[Event], kind: type, seq: int, byte: int = 4) -> list[Event]:
    """The events with one payload bit of a frame flipped (a corruption the CRC must catch)."""
    out: list[Event] = []
    for t, item in events:
        if isinstance(item, kind) and item.seq == seq:  # type: ignore[attr-defined]
            arbitration_id, data = get_codec().encode(item)  # type: ignore[arg-type]
            raw = bytearray(data)
            raw[byte] ^= 0x01
            item = (arbitration_id, bytes(raw))
        out.append((t, item))
    return out


def messages(events: list[Event]) -> list[can.Message]:
    return [message(t, item) for t, item in sorted(events, key=lambda e: e[0])]


def write_capture(path: Path, events: list[Event]) -> Path:
    """Write the events with python-can's own writer for path's suffix, as a run does."""
    with can.Logger(str(path)) as writer:
        for m in messages(events):
            writer.on_message_received(m)
    return path


# --- reading ------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_every_format_reads_back_what_was_written(tmp_path: Path, suffix: str) -> None:
    events = loop(20, reaction_us=[100 + 7 * k for k in range(20)]) + [(5_500, (0x123, b"\x01\x02"))]
    written = messages(events)
    cap = read_capture(write_capture(tmp_path / f"capture{suffix}", events))
    assert len(cap) == len(written)
    assert [int(i) for i in cap.arbitration_id] == [m.arbitration_id for m in written]
    # the capture keeps the first 8 bytes of each payload (the SecOC trailer is the receivers' business)
    assert [cap.data[i, : min(8, cap.dlc[i])].tobytes() for i in range(len(cap))] == [bytes(m.data)[:8] for m in written]
    # ASC stores times relative to the first frame, BLF relative to a ms-resolution start
    # time: the spacing, to the microsecond, is what every format keeps.
    expected_us = [t for t, _ in sorted(events, key=lambda e: e[0])]
    assert (cap.t_us - cap.t_us[0]).tolist() == expected_us
    assert check_capture(cap).pairing.answered == 20


def test_decoded_tracks_carry_physical_values(tmp_path: Path) -> None:
    events = [(k * 1000, ws(k, w=10.0 + k)) for k in range(5)]
    cap = read_capture(write_capture(tmp_path / "capture.log", events))
    track = cap.track("WheelSpeed")
    assert track.signal("WheelSpeedMeas").tolist() == pytest.approx([10.0, 11.0, 12.0, 13.0, 14.0])
    assert track.field("seq").tolist() == [0, 1, 2, 3, 4]
    assert isinstance(track.frames[0], WheelSpeed)


@pytest.mark.parametrize("name, content", [
    ("garbage.log", "this is not a candump line\n"),
    ("garbage.blf", "not a BLF file at all, " * 20),
    ("garbage.asc", "nothing that looks like a frame\n"),
    ("empty.log", ""),
    ("capture.xyz", "(1.0) vcan0 0B0#00\n"),
])  # fmt: skip
def test_unreadable_captures_raise_one_line(tmp_path: Path, name: str, content: str) -> None:
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(CaptureError) as info:
        read_capture(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_missing_capture_raises(tmp_path: Path) -> None:
    with pytest.raises(CaptureError, match="no such capture file"):
        read_capture(tmp_path / "nope.log")


# --- the check ----------------------------------------------------------------------------


def check(events: list[Event]):  # noqa: ANN201 - CaptureReport
    return check_capture(capture_from_messages(messages(events)))


def test_a_clean_loop_passes() -> None:
    report = check(loop(50) + [(k * 10_000 + 300, EcuStatus(20.0, -0.05, -0.1, 0.05, EcuMode.ABS_ACTIVE,
                                                             FaultFlag.NONE, 0)) for k in range(5)])  # fmt: skip
    assert report.ok, report.failures
    assert report.counts["WheelSpeed"] == report.counts["BrakeCmd"] == 50
    assert report.counts["EcuStatus"] == 5
    assert report.seq.contiguous and (report.seq.first, report.seq.last) == (0, 49)
    assert (report.pairing.periods, report.pairing.answered) == (50, 50)
    assert report.unknown_ids == {} and report.rejections == {}


def test_an_unanswered_wheelspeed_fails() -> None:
    report = check(without(loop(30), BrakeCmd, 12))
    assert report.pairing.unanswered == 1 and report.pairing.unanswered_examples == (12,)
    assert not report.ok and any("without a BrakeCmd" in f for f in report.failures)


def test_the_last_period_cut_off_by_the_capture_end_is_not_a_failure() -> None:
    report = check(without(loop(30), BrakeCmd, 29))
    assert (report.pairing.unanswered, report.pairing.unanswered_at_end) == (0, 1)
    assert report.ok


def test_a_duplicate_answer_fails() -> None:
    report = check(loop(30) + [(10_400, bc(10))])
    assert report.pairing.duplicate_answers == 1 and report.pairing.unanswered == 0
    assert not report.ok


def test_an_answer_to_an_unknown_seq_fails() -> None:
    report = check(loop(30) + [(10_500, bc(777))])
    assert report.pairing.unknown_answers == 1 and report.pairing.unknown_examples == (777,)
    assert not report.ok


def test_answers_to_wheelspeeds_before_the_capture_started_are_set_apart() -> None:
    report = check([(0, bc(65535))] + [(t + 500, f) for t, f in loop(10)])
    assert (report.pairing.unknown_answers, report.pairing.answers_before_start) == (0, 1)
    assert report.ok


def test_a_seq_gap_is_reported_with_its_place() -> None:
    events = without(without(without(without(loop(30), WheelSpeed, 10), BrakeCmd, 10), WheelSpeed, 11), BrakeCmd, 11)
    report = check(events)
    assert (report.seq.gaps, report.seq.missing, report.seq.gap_examples) == (1, 2, ((9, 2),))
    assert not report.seq.contiguous and not report.ok
    assert report.pairing.unanswered == 0  # a period never sent is a gap, not an unanswered one


def test_a_repeated_wheelspeed_is_one_period_timed_from_its_first_frame() -> None:
    events = loop(20) + [(7_050, ws(7))]  # the plant sent seq 7 twice, 50 us apart
    cap = capture_from_messages(messages(events))
    report = check_capture(cap)
    assert report.seq.duplicates == 1 and not report.seq.contiguous
    assert (report.pairing.periods, report.pairing.unanswered) == (20, 0)
    assert pair_answers(cap).reaction_us.tolist() == [150.0] * 20


def test_seq_wrap_65535_to_0_is_contiguous() -> None:
    report = check(loop(12, first_seq=65530))
    assert report.seq.contiguous and report.seq.wraps == 1
    assert (report.seq.first, report.seq.last) == (65530, 5)
    assert report.ok


def test_unwrap_seq_steps() -> None:
    from dbc import unwrap as unwrap_seq

    assert unwrap_seq(np.array([65534, 65535, 0, 1, 1, 0])).tolist() == [65534, 65535, 65536, 65537, 65537, 65536]


def test_pairing_is_right_when_seq_values_recur_across_wraps() -> None:
    # 70000 periods: seq values 0..4463 occur twice, 65536 periods apart. Drop the answer
    # of the second seq 100 only: the first must keep its own answer, the second none.
    n = 70_000
    reactions = [100 + 10 * (k % 7) for k in range(n)]
    events = [e for e in loop(n, reaction_us=reactions) if not (isinstance(e[1], BrakeCmd) and e[0] > 65_536_000
                                                                 and e[1].seq == 100)]  # fmt: skip
    cap = capture_from_messages(messages(events))
    report = check_capture(cap)
    assert report.seq.contiguous and report.seq.wraps == 1
    assert report.pairing.unanswered == 1 and report.pairing.unanswered_examples == (100,)
    assert report.pairing.unknown_answers == report.pairing.duplicate_answers == 0
    pairing = pair_answers(cap)
    assert pairing.period_seq[~pairing.answered].tolist() == [65_536 + 100]
    assert pairing.reaction_us.tolist() == [r for k, r in enumerate(reactions) if k != 65_536 + 100]


def reference_pairing(events: list[Event]) -> tuple[list[int], list[int]]:
    """Pairing the slow, obvious way: (answers per period, period of each BrakeCmd or -1)."""
    last_period_of_seq: dict[int, int] = {}
    answers: list[int] = []
    bc_period: list[int] = []
    unwrapped = prev = None
    for _, f in sorted(events, key=lambda e: e[0]):
        if isinstance(f, WheelSpeed):
            step = None if prev is None else (f.seq - prev + 32768) % 65536 - 32768
            prev = f.seq
            if step == 0:
                continue  # a repeat: same period
            unwrapped = f.seq if unwrapped is None else unwrapped + step
            last_period_of_seq[f.seq] = len(answers)
            answers.append(0)
        elif isinstance(f, BrakeCmd):
            p = last_period_of_seq.get(f.seq, -1)
            bc_period.append(p)
            if p >= 0:
                answers[p] += 1
    return answers, bc_period


@settings(max_examples=60, deadline=None)
@given(first=st.integers(65500, 65535),
       ops=st.lists(st.tuples(st.sampled_from(["ws", "ws", "ws", "bc", "bc", "bc", "stale"]),
                              st.sampled_from([0, 1, 1, 1, 2])), max_size=80))  # fmt: skip
def test_vectorised_pairing_matches_the_obvious_one(first: int, ops: list[tuple[str, int]]) -> None:
    seq, events = first, [(0, ws(first))]
    for k, (op, n) in enumerate(ops, start=1):
        if op == "ws":
            seq = (seq + n) & 0xFFFF  # n = 0 repeats, 2 skips one
            events.append((k * 100, ws(seq)))
        else:  # an answer to the current seq, or to one n periods old
            events.append((k * 100, bc((seq - (n if op == "stale" else 0)) & 0xFFFF)))
    answers, bc_period = reference_pairing(events)
    pairing = pair_answers(capture_from_messages(messages(events)))
    assert pairing.answers.tolist() == answers
    assert pairing.bc_period.tolist() == bc_period


def test_a_flipped_bit_in_a_wheelspeed_is_a_bad_crc() -> None:
    report = check(flipped(loop(30), WheelSpeed, 3))
    assert report.rejections == {"WheelSpeed": {"BAD_CRC": 1}}
    assert any("bad E2E CRC" in f for f in report.failures)
    assert report.seq.gap_examples == ((2, 1),)  # a corrupt frame's seq cannot be trusted
    assert report.pairing.unknown_examples == (3,)  # so its answer answers nothing seen


def test_a_flipped_bit_in_a_brakecmd_leaves_its_period_unanswered() -> None:
    report = check(flipped(loop(30), BrakeCmd, 5, byte=6))
    assert report.rejections == {"BrakeCmd": {"BAD_CRC": 1}}
    assert report.pairing.unanswered_examples == (5,)


def test_unknown_ids_are_reported_without_failing() -> None:
    ext = can.Message(arbitration_id=0x1ABCDE, data=bytes(8), is_extended_id=True)
    report = check(loop(10) + [(2_500, (0x123, bytes(8))), (3_500, ext), (4_500, (0x123, b"\x00"))])
    assert report.unknown_ids == {"0x001ABCDE": 1, "0x123": 2}
    assert report.ok


# --- commands -----------------------------------------------------------------------------


def test_decode_prints_every_frame_like_cantools(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_capture(tmp_path / "capture.log", loop(3) + [(2_600, (0x7FF, b"\xAA"))])
    assert main(["decode", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 7
    assert lines[0].startswith("1700000000.000000 WheelSpeed(WheelSpeed_CRC: ")
    assert "SensorStatus: OK, WheelSpeed_Seq: 0, WheelSpeedMeas: 80.0 rad/s, BrakeDemand: 1000.0 Nm)" in lines[0]
    assert "BrakeCmd_Seq: 0, BrakeTorqueReq: 500.0 Nm, EcuFaultFlags: 0)" in lines[1]
    assert lines[-1] == "1700000000.002600 0x7FF rejected, unknown identifier [AA]"


def test_decode_check_exit_status_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = write_capture(tmp_path / "good.log", loop(10))
    bad = write_capture(tmp_path / "bad.log", flipped(loop(10), WheelSpeed, 4))
    assert main(["decode", str(good), "--check"]) == 0
    assert "check: ok" in capsys.readouterr().out
    assert main(["decode", str(bad), "--check", "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] is False and doc["rejections"] == {"WheelSpeed": {"BAD_CRC": 1}}
    assert main(["decode", str(bad)]) == 1  # the frames are printed, the status still tells
    assert "check failed" in capsys.readouterr().err


def test_decode_json_lines(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_capture(tmp_path / "capture.asc", loop(2))
    assert main(["decode", str(path), "--json"]) == 0
    recs = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["message"] for r in recs] == ["WheelSpeed", "BrakeCmd"] * 2
    assert recs[1]["signals"]["EcuMode"] == "ABS_ACTIVE" and recs[1]["signals"]["BrakeCmd_Seq"] == 0


def test_plot_writes_a_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    events = loop(100) + [
        (k * 10_000 + 200, EcuStatus(20.0 - k, -0.01 * k, -0.1, 0.0, EcuMode.ABS_ACTIVE, FaultFlag.NONE, 0))
        for k in range(10)
    ] + [(k * 10_000 + 300, PlantTruth(20.0 - k, 60.0, -0.01 * k, 0.8, 400.0)) for k in range(10)]
    path = write_capture(tmp_path / "capture.blf", events)
    assert main(["plot", str(path)]) == 0
    out = tmp_path / "capture_signals.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", str(path), "--signals", "WheelSpeed.WheelSpeedMeas,SlipTrue", "--out",
                 str(tmp_path / "two.png")]) == 0  # fmt: skip
    assert (tmp_path / "two.png").is_file()


def test_plot_names_an_unknown_signal(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_capture(tmp_path / "capture.log", loop(3))
    assert main(["plot", str(path), "--signals", "WheelSpeed.NoSuchSignal"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "WheelSpeed.NoSuchSignal" in err


# --- the same files through cantools and can-utils ----------------------------------------


def test_cantools_decode_reads_python_can_candump_lines(tmp_path: Path) -> None:
    """python-can's .log writer ends each line with ' R' (or ' T'); cantools' candump
    pattern accepts that flag, so the documented invocation decodes every frame."""
    path = write_capture(tmp_path / "capture.log", loop(5))
    assert path.read_text().splitlines()[0].endswith(" R")
    with path.open() as stdin:
        out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC_PATH)],
                             stdin=stdin, capture_output=True, text=True, check=True).stdout  # fmt: skip
    lines = out.splitlines()
    assert len(lines) == 10 and all(" :: " in line for line in lines)
    assert sum("WheelSpeed(" in line for line in lines) == sum("BrakeCmd(" in line for line in lines) == 5


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils (log2asc) not installed")
def test_can_utils_log2asc_converts_python_can_candump_files(tmp_path: Path) -> None:
    events = loop(10, reaction_us=[100 * (k + 1) for k in range(10)])
    path = write_capture(tmp_path / "capture.log", events)
    asc = tmp_path / "from_log2asc.asc"
    subprocess.run(["log2asc", "-I", str(path), "-O", str(asc), "vcan0"], check=True, capture_output=True)
    ours, theirs = read_capture(path), read_capture(asc)
    assert theirs.arbitration_id.tolist() == ours.arbitration_id.tolist()
    assert np.array_equal(theirs.data, ours.data)
    assert (theirs.t_us - theirs.t_us[0]).tolist() == (ours.t_us - ours.t_us[0]).tolist()
    assert pair_answers(theirs).reaction_us.tolist() == [100.0 * (k + 1) for k in range(10)]


def _can_sockets() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError):
        return False
    return True


@pytest.mark.skipif(shutil.which("canplayer") is None, reason="can-utils (canplayer) not installed")
@pytest.mark.skipif(not _can_sockets(), reason="canplayer opens a CAN_RAW socket even for stdout=, and this kernel has no CAN")
def test_can_utils_canplayer_replays_python_can_candump_files(tmp_path: Path) -> None:
    path = write_capture(tmp_path / "capture.log", loop(5))
    out = subprocess.run(["canplayer", "-t", "-I", str(path), "stdout=vcan0"], capture_output=True,
                         text=True, check=True, timeout=30).stdout  # fmt: skip
    assert out.splitlines() == path.read_text().splitlines()  # its parser accepted every line
