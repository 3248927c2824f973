"""The DBC file itself: loads strictly in cantools and in canmatrix, dumps cleanly, and
carries what the contract promises (IDs, timing, units, ranges, value tables, E2E)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import canmatrix.formats
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dbc
from dbc.secoc import secoc_layout
from dbc import DBC_PATH, FaultFlag, cycle_time_ms, e2e_data_ids, load_database, send_type

# name: (frame ID, sender, cycle ms, send type, E2E)
EXPECTED = {
    "BrakeCmd": (0x0A0, "ECU", 1, "Event", True),
    "WheelSpeed": (0x0B0, "PLANT", 1, "Cyclic", True),
    "VehicleSpeedRef": (0x0B1, "PLANT", 1, "Cyclic", True),
    "BenchControl": (0x300, "BENCH", 0, "Event", False),
    "EcuStatus": (0x400, "ECU", 10, "Cyclic", False),
    "EcuDiag": (0x401, "ECU", 10, "Cyclic", False),
    "PlantTruth": (0x500, "PLANT", 10, "Cyclic", False),
    "UdsRequest": (0x7E0, "TESTER", 0, "Event", False),
    "UdsResponse": (0x7E8, "ECU", 0, "Event", False),
}
RAW = ("UdsRequest", "UdsResponse")  # ISO-TP frames, passed through raw


SECURED = {"BrakeCmd", "WheelSpeed", "VehicleSpeedRef", "BenchControl"}  # AUTOSAR SecOC


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    return load_database()


def test_packaged_next_to_the_module() -> None:
    assert DBC_PATH.is_file()
    assert DBC_PATH.parent == Path(dbc.__file__).parent


def test_loads_strictly_in_cantools(db: cantools.database.can.Database) -> None:
    fresh = cantools.database.load_file(str(DBC_PATH), strict=True)
    assert [m.name for m in fresh.messages] == [m.name for m in db.messages]
    assert sorted(n.name for n in db.nodes) == ["BENCH", "ECU", "PLANT", "TESTER"]
    assert load_database() is db  # cached


def test_messages_ids_senders_and_timing(db: cantools.database.can.Database) -> None:
    assert {m.name for m in db.messages} == set(EXPECTED)
    for m in db.messages:
        frame_id, sender, cycle, kind, e2e = EXPECTED[m.name]
        assert (m.frame_id, m.senders, cycle_time_ms(m), send_type(m)) == (
            frame_id, [sender], cycle, kind
        ), m.name
        fd = m.name in SECURED or m.name == "EcuDiag"  # SecOC needs 16 bytes (dbc/README.md); so do the counts
        assert (m.length, m.is_fd, m.is_extended_frame) == ((16, True, False) if fd else (8, False, False)), m.name
        assert (e2e_data_ids(m) is not None) == e2e, m.name
        assert (secoc_layout(m) is not None) == (m.name in SECURED), m.name


def test_every_message_sets_its_cycle_time_and_send_type(db: cantools.database.can.Database) -> None:
    for m in db.messages:
        assert "GenMsgCycleTime" in m.dbc.attributes, m.name
        assert "GenMsgSendType" in m.dbc.attributes, m.name
        if send_type(m) == "Cyclic":
            assert m.cycle_time == cycle_time_ms(m) > 0


def test_priorities_loop_before_bench_before_status(db: cantools.database.can.Database) -> None:
    ids = {m.name: m.frame_id for m in db.messages}
    loop = [ids[n] for n in ("BrakeCmd", "WheelSpeed", "VehicleSpeedRef")]
    status = [ids[n] for n in ("EcuStatus", "EcuDiag", "PlantTruth")]
    assert max(loop) < ids["BenchControl"] < min(status)
    assert max(status) < min(ids[n] for n in RAW)  # diagnostics last: they never delay the loop


def test_raw_messages_are_one_pdu_signal(db: cantools.database.can.Database) -> None:
    for name in RAW:
        (s,) = db.get_message_by_name(name).signals
        assert (s.name, s.start, s.length, s.is_signed, s.scale) == (f"{name}_Pdu", 0, 64, False, 1)


def test_signals_have_units_ranges_and_comments(db: cantools.database.can.Database) -> None:
    for m in db.messages:
        assert m.comment, m.name
        for s in m.signals:
            assert s.comment, f"{m.name}.{s.name}"
            assert s.minimum is not None and s.maximum is not None, s.name
            # Intel, except SecOC's freshness and MAC: MSB first, as AUTOSAR (and cantools) pack them
            secoc = s.name.endswith(("_Freshness", "_MAC"))
            assert s.byte_order == ("big_endian" if secoc else "little_endian"), s.name
            if s.scale != 1:
                assert s.unit or s.name.startswith(("Slip", "Sliding", "RoadMu")), s.name


def test_enum_signals_have_value_tables(db: cantools.database.can.Database) -> None:
    with_choices = {
        (m.name, s.name) for m in db.messages for s in m.signals if s.choices
    }
    assert with_choices == {
        ("BrakeCmd", "EcuMode"),
        ("WheelSpeed", "SensorStatus"),
        ("VehicleSpeedRef", "RefSensorStatus"),
        ("BenchControl", "BenchCommand"),
        ("BenchControl", "BenchMode"),
        ("BenchControl", "BenchReason"),
        ("EcuStatus", "EcuStatus_EcuMode"),
        ("EcuDiag", "IdsLastKind"),
    }


def test_e2e_layout_and_data_ids(db: cantools.database.can.Database) -> None:
    all_ids: list[int] = []
    for m in db.messages:
        ids = e2e_data_ids(m)
        if ids is None:
            continue
        assert len(ids) == 16
        all_ids += ids
        crc = m.get_signal_by_name(f"{m.name}_CRC")
        counter = m.get_signal_by_name(f"{m.name}_Counter")
        assert (crc.start, crc.length, counter.start, counter.length) == (0, 8, 8, 4)
    # distinct across messages: a payload sent under the wrong ID always fails the CRC
    assert len(set(all_ids)) == len(all_ids) == 48


def test_fault_flag_bits_are_the_documented_ones(db: cantools.database.can.Database) -> None:
    for msg, sig in (("EcuStatus", "FaultFlags"),):
        comment = db.get_message_by_name(msg).get_signal_by_name(sig).comment
        documented = {int(b): name for b, name in re.findall(r"bit (\d) ([A-Z_]+)", comment)}
        assert documented == {f.value.bit_length() - 1: f.name for f in FaultFlag if f}


def _bits(s: cantools.database.can.Signal) -> int:
    """The frame bits a signal occupies (little-endian bit numbering)."""
    if s.byte_order == "little_endian":
        return ((1 << s.length) - 1) << s.start
    msb_byte, bits = s.start // 8, 0  # Motorola: start is the MSB, bits run down and into the next bytes
    for i in range(s.length):
        pos = s.start % 8 - i
        byte = msb_byte + (-(pos // 8) if pos < 0 else 0)
        bits |= 1 << (byte * 8 + pos % 8)
    return bits


def test_signal_layout_fits_the_frame(db: cantools.database.can.Database) -> None:
    for m in db.messages:
        used = 0
        for s in m.signals:
            bits = _bits(s)
            assert used & bits == 0 and bits < 1 << (8 * m.length), f"{m.name}.{s.name}"
            used |= bits


def test_canmatrix_reads_the_same_contract(db: cantools.database.can.Database) -> None:
    matrix = canmatrix.formats.loadp_flat(str(DBC_PATH))
    frames = {f.name: f for f in matrix.frames}
    assert set(frames) == {m.name for m in db.messages}
    for m in db.messages:
        f = frames[m.name]
        assert (f.arbitration_id.id, f.size, f.arbitration_id.extended) == (m.frame_id, m.length, False)
        assert int(f.attributes["GenMsgCycleTime"]) == cycle_time_ms(m)
        assert f.attributes["GenMsgSendType"] == send_type(m)
        sigs = {s.name: s for s in f.signals}
        assert set(sigs) == {s.name for s in m.signals}
        for s in m.signals:
            c = sigs[s.name]
            little = s.byte_order == "little_endian"  # canmatrix numbers a Motorola start bit its own way
            assert (c.start_bit if little else s.start, c.size, c.is_little_endian, c.is_signed) == (
                s.start, s.length, little, s.is_signed
            ), s.name
            assert (float(c.factor), float(c.offset)) == (float(s.scale), float(s.offset))
            assert (float(c.min), float(c.max)) == (float(s.minimum), float(s.maximum))
            assert c.unit == (s.unit or "")
            assert {int(k): v for k, v in c.values.items()} == {
                int(k): str(v) for k, v in (s.choices or {}).items()
            }


def test_cantools_dump_prints_cleanly() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(DBC_PATH)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert "warning" not in (proc.stdout + proc.stderr).lower()
    assert proc.stderr == ""
    for name in EXPECTED:
        assert f"Name:           {name}" in proc.stdout


def _raw_strategy(signal: cantools.database.can.Signal) -> st.SearchStrategy[int]:
    lo = round((signal.minimum - signal.offset) / signal.scale)
    hi = min(round((signal.maximum - signal.offset) / signal.scale), (1 << signal.length) - 1)
    if signal.choices:
        return st.sampled_from(sorted(int(k) for k in signal.choices))
    return st.integers(lo, hi)


@pytest.mark.parametrize("name", sorted(EXPECTED))
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_cantools_round_trip_over_the_whole_range(name: str, data: st.DataObject) -> None:
    """Every raw value inside min/max encodes strictly and decodes to itself (in cantools)."""
    message = load_database().get_message_by_name(name)
    raw = {s.name: data.draw(_raw_strategy(s), label=s.name) for s in message.signals}
    physical = {s.name: raw[s.name] * s.scale + s.offset for s in message.signals}
    payload = message.encode(physical, strict=True)
    assert message.decode(payload, decode_choices=False, scaling=False) == raw
    assert message.decode(payload, decode_choices=False) == pytest.approx(physical, abs=1e-12)
