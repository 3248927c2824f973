"""The fast codec: bit-identical to cantools, quantise, rejections, and never raising."""

from __future__ import annotations

import enum
import math
from typing import Any

import can
import cantools
import pytest
from cantools.autosar.end_to_end import check_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import (
    DBC_PATH,
    MESSAGE_TYPES,
    BenchCommand,
    BenchControl,
    BenchMode,
    BrakeCmd,
    Codec,
    EcuMode,
    EcuStatus,
    FaultFlag,
    LayoutError,
    PlantTruth,
    RefSensorStatus,
    Rejected,
    Rejection,
    SensorStatus,
    VehicleSpeedRef,
    WheelSpeed,
    get_codec,
    load_database,
    quantise,
    to_message,
)
from dbc.codec import MessageSpec
from dbc.layout import Field

CODEC = get_codec()
SPECS = {s.name: s for s in CODEC.specs if not s.raw}  # signal messages; raw ones below
RAW_SPECS = {s.name: s for s in CODEC.specs if s.raw}
E2E_NAMES = sorted(n for n, s in SPECS.items() if s.e2e is not None)
FLOAT_SIGNALS = sorted(
    (s.name, f.signal.name) for s in CODEC.specs for f in s.fields if f.kind == "float"
)


def _value_of_raw(field: Field, raw: int) -> Any:
    if field.kind in ("enum", "flags"):
        return field.py_type(raw)
    if field.kind == "int":
        return raw
    return raw * field.scale + field.offset


def _field_values(field: Field) -> st.SearchStrategy[Any]:
    """Values on the signal's grid, over its whole range."""
    if field.kind == "enum":
        return st.sampled_from(list(field.py_type))  # type: ignore[call-overload]
    raws = st.integers(field.raw_min, field.raw_max)
    return raws.map(lambda r: _value_of_raw(field, r))


def frames(spec: MessageSpec, values: Any = _field_values) -> st.SearchStrategy[Any]:
    return st.tuples(*(values(f) for f in spec.fields)).map(spec.frame_type._make)


def _cantools_signals(spec: MessageSpec, frame: Any, crc: int) -> dict[str, Any]:
    out = {f.signal.name: getattr(frame, f.name) for f in spec.fields}
    for s in spec.message.signals:
        # signals without a field: the E2E CRC, and the SecOC freshness and MAC (0 until authenticated)
        out.setdefault(s.name, crc if s.name.endswith("_CRC") else 0)
    return {k: (int(v) if isinstance(v, enum.Enum) else v) for k, v in out.items()}


def _assert_decodes_like_cantools(spec: MessageSpec, data: bytes, ours: Any) -> None:
    theirs = spec.message.decode(data, decode_choices=False)
    for f in spec.fields:
        assert getattr(ours, f.name) == theirs[f.signal.name], f.signal.name


# --- bit-identical to cantools ------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(SPECS))
@settings(max_examples=80, deadline=None)
@given(data=st.data())
def test_encode_and_decode_match_cantools_over_the_whole_range(name: str, data: st.DataObject) -> None:
    spec = SPECS[name]
    frame = data.draw(frames(spec))
    arbitration_id, payload = CODEC.encode(frame)
    assert arbitration_id == spec.frame_id
    assert payload == spec.message.encode(_cantools_signals(spec, frame, payload[0]), strict=True)
    decoded = CODEC.decode(arbitration_id, payload)
    assert decoded == frame
    _assert_decodes_like_cantools(spec, payload, decoded)


def _any_float_in_range(field: Field) -> st.SearchStrategy[Any]:
    if field.kind != "float":
        return _field_values(field)
    return st.floats(field.minimum, field.maximum)


@pytest.mark.parametrize("name", sorted({m for m, _ in FLOAT_SIGNALS}))
@settings(max_examples=80, deadline=None)
@given(data=st.data())
def test_encode_of_off_grid_values_matches_cantools(name: str, data: st.DataObject) -> None:
    spec = SPECS[name]
    frame = data.draw(frames(spec, _any_float_in_range))
    payload = spec.encode(frame)
    assert payload == spec.message.encode(_cantools_signals(spec, frame, payload[0]), strict=True)


@pytest.mark.parametrize("name", sorted(SPECS))
@given(payload=st.binary(min_size=16, max_size=16))
def test_decode_of_any_payload_matches_cantools(name: str, payload: bytes) -> None:
    spec = SPECS[name]
    payload = payload[: spec.length]
    if spec.e2e is not None:  # E2E protects the 8-byte payload; SecOC's bytes follow it
        payload = spec.e2e.protect(payload[:8]) + payload[8:]
    result = spec.decode(payload)
    theirs = spec.message.decode(payload, decode_choices=False)
    defined = all(
        theirs[f.signal.name] in set(f.py_type) for f in spec.fields if f.kind == "enum"
    )
    if defined:
        _assert_decodes_like_cantools(spec, payload, result)
    else:
        assert result == Rejected(spec.frame_id, Rejection.OUT_OF_RANGE, name)


@pytest.mark.parametrize("name", E2E_NAMES)
@given(data=st.data())
def test_encoded_crc_is_valid_for_cantools(name: str, data: st.DataObject) -> None:
    spec = SPECS[name]
    frame = data.draw(frames(spec))
    payload = spec.encode(frame)
    assert spec.e2e is not None
    assert check_profile2_crc(payload[:8], spec.e2e.data_ids[frame.counter]) is True  # the SecOC bytes follow
    assert payload[1] & 0x0F == frame.counter


# --- quantise -----------------------------------------------------------------------------


def _frame_with(spec: MessageSpec, field_name: str, value: float) -> Any:
    base = [_value_of_raw(f, max(f.raw_min, 0)) for f in spec.fields]
    frame = spec.frame_type._make(base)
    return frame._replace(**{field_name: value})


@pytest.mark.parametrize(("message", "signal"), FLOAT_SIGNALS)
@given(value=st.floats(allow_nan=False, allow_infinity=True))
def test_quantise_equals_encode_then_decode(message: str, signal: str, value: float) -> None:
    spec = SPECS[message]
    field = next(f for f in spec.fields if f.signal.name == signal)
    q = quantise(message, signal, value)
    decoded = spec.decode(spec.encode(_frame_with(spec, field.name, value)))
    assert q == getattr(decoded, field.name)
    tol = abs(field.scale) * 1e-6  # raw * scale may miss the DBC's decimal max by an ulp
    assert field.minimum - tol <= q <= field.maximum + tol
    clipped = min(max(value, field.minimum), field.maximum)
    assert abs(q - clipped) <= abs(field.scale) / 2 + 1e-9
    assert quantise(message, signal, q) == q  # idempotent


def test_quantise_examples() -> None:
    # exactly cantools' raw * scale, with the raw rounded and saturated
    assert quantise("WheelSpeed", "WheelSpeedMeas", 88.2024) == 44101 * 0.002
    assert quantise("WheelSpeed", "WheelSpeedMeas", 1e9) == 65535 * 0.002
    assert quantise("BrakeCmd", "BrakeTorqueReq", -5.0) == 0.0
    assert quantise("VehicleSpeedRef", "VehicleSpeedRefMeas", 27.7777) == 27778 * 0.001
    assert quantise("EcuStatus", "SlipEst", -0.12345) == -123 * 0.001
    assert quantise("EcuStatus", "SlipEst", -math.inf) == -1024 * 0.001
    assert quantise("PlantTruth", "BrakeTorqueApplied", 1001.0) == 1000.0  # 2 N m steps, half to even
    with pytest.raises(ValueError):
        quantise("WheelSpeed", "WheelSpeedMeas", math.nan)
    with pytest.raises(KeyError):
        quantise("WheelSpeed", "WheelSpeed_CRC", 1.0)


# --- encode: saturation, wrapping, errors -------------------------------------------------


def _wheel(**kw: Any) -> WheelSpeed:
    base = WheelSpeed(0, SensorStatus.OK, 0, 10.0, 0.0)
    return base._replace(**kw)


def test_encode_saturates_physical_and_wraps_integers() -> None:
    spec = SPECS["WheelSpeed"]
    out = spec.decode(spec.encode(_wheel(wheel_speed_meas=-3.0, brake_demand=9e9, seq=70000, counter=17)))
    assert out == WheelSpeed(1, SensorStatus.OK, 70000 & 0xFFFF, 0.0, 6553.5)


def test_encode_rejects_what_no_frame_can_carry() -> None:
    with pytest.raises(ValueError):
        CODEC.encode(_wheel(wheel_speed_meas=math.nan))
    with pytest.raises(ValueError):
        CODEC.encode(_wheel(sensor_status=7))
    with pytest.raises(KeyError):
        CODEC.encode((1, 2, 3))  # type: ignore[arg-type]


def test_flags_and_enums_decode_to_their_types() -> None:
    flags = FaultFlag.BAD_CRC | FaultFlag.DEADLINE_MISS
    cmd = BrakeCmd(5, EcuMode.FALLBACK, 9, 100.0, flags)
    out = CODEC.decode(*CODEC.encode(cmd))
    assert isinstance(out, BrakeCmd)
    assert out.ecu_fault_flags is flags and out.ecu_mode is EcuMode.FALLBACK
    status = EcuStatus(22.5, -0.2, -0.15, -0.05, EcuMode.ABS_ACTIVE, FaultFlag.NONE, 255)
    assert CODEC.decode(*CODEC.encode(status)) == status


# --- receiver: counter rules, rejections --------------------------------------------------


def _wheel_data(counter: int, **kw: Any) -> bytes:
    return CODEC.encode(_wheel(counter=counter, **kw))[1]


WS_ID = SPECS["WheelSpeed"].frame_id


def _reasons(rx: Any, counters: list[int]) -> list[Rejection | None]:
    out = []
    for c in counters:
        r = rx.receive(WS_ID, _wheel_data(c, seq=c))
        out.append(r.reason if isinstance(r, Rejected) else None)
    return out


def test_receiver_counter_rules() -> None:
    rx = CODEC.receiver(accept=(WheelSpeed,))
    n, rep, skip = None, Rejection.REPEATED_COUNTER, Rejection.SKIPPED_COUNTER
    assert _reasons(rx, [14, 15, 0, 1, 1, 2, 4, 5]) == [n, None, None, None, rep, None, skip, None]
    rx.reset(WheelSpeed)
    assert _reasons(rx, [9, 10]) == [n, None]
    assert rx.checker(WheelSpeed).reference == 10


def test_receiver_rejections() -> None:
    rx = CODEC.receiver(accept=(WheelSpeed, BenchControl))
    good = _wheel_data(1)
    assert rx.receive(0x123, good) == Rejected(0x123, Rejection.UNKNOWN_ID, None)
    assert rx.receive(WS_ID, good, is_extended_id=True) == Rejected(WS_ID, Rejection.UNKNOWN_ID, None)
    for dlc in range(8):
        assert rx.receive(WS_ID, good[:dlc]).reason is Rejection.WRONG_DLC
    assert rx.receive(WS_ID, good + b"\x00").reason is Rejection.WRONG_DLC
    bad = bytearray(good)
    bad[5] ^= 0x10
    assert rx.receive(WS_ID, bad).reason is Rejection.BAD_CRC
    # frames of the contract this node does not read are ignored, not rejected
    assert rx.receive(SPECS["PlantTruth"].frame_id, bytes(8)) is None
    assert isinstance(rx.receive(WS_ID, good), WheelSpeed)  # the first frame sets the reference
    assert isinstance(rx.receive(WS_ID, _wheel_data(2)), WheelSpeed)


def test_out_of_range_frame_still_advances_the_counter() -> None:
    rx = CODEC.receiver(accept=(WheelSpeed,))
    spec = SPECS["WheelSpeed"]
    assert spec.e2e is not None
    rx.receive(WS_ID, _wheel_data(1))
    odd = bytearray(_wheel_data(2))
    odd[1] = (odd[1] & 0x0F) | 0x90  # SensorStatus 9: not in the value table
    odd = bytearray(spec.e2e.protect(odd[:8]) + bytes(odd[8:]))
    assert rx.receive(WS_ID, odd).reason is Rejection.OUT_OF_RANGE
    assert isinstance(rx.receive(WS_ID, _wheel_data(3)), WheelSpeed)


def test_non_e2e_message_range_check() -> None:
    rx = CODEC.receiver(accept=(BenchControl,))
    bench_id = SPECS["BenchControl"].frame_id
    ok = BenchControl(BenchCommand.START, BenchMode.LOCKSTEP, 7, 42)
    assert rx.receive(bench_id, CODEC.encode(ok)[1]) == ok
    assert rx.receive(bench_id, bytes([0x0F] + [0] * 15)).reason is Rejection.OUT_OF_RANGE


def test_receiver_accepts_only_contract_types() -> None:
    with pytest.raises(KeyError):
        CODEC.receiver(accept=(int,))


def _frame_strategy() -> st.SearchStrategy[tuple[int, bool, bytes]]:
    ids = st.one_of(st.integers(0, 0x7FF), st.sampled_from([s.frame_id for s in CODEC.specs]))
    raw = st.tuples(ids, st.booleans(), st.one_of(st.binary(min_size=0, max_size=8), st.binary(min_size=16, max_size=16)))
    valid = st.sampled_from(E2E_NAMES).flatmap(
        lambda n: st.tuples(
            st.just(SPECS[n].frame_id), st.just(False), frames(SPECS[n]).map(SPECS[n].encode)
        )
    )
    return st.one_of(raw, valid, valid)


@settings(max_examples=300, deadline=None)
@given(st.lists(_frame_strategy(), max_size=40))
def test_random_frames_never_raise_and_are_accepted_only_when_right(
    frames_in: list[tuple[int, bool, bytes]],
) -> None:
    rx = CODEC.receiver()
    reference: dict[int, int] = {}  # independent model of the counter rule
    for arbitration_id, extended, data in frames_in:
        result = rx.receive(arbitration_id, data, is_extended_id=extended)
        spec = None if extended else CODEC._by_id.get(arbitration_id)
        assert result is not None  # this receiver accepts every message
        if spec is None:
            assert result == Rejected(arbitration_id, Rejection.UNKNOWN_ID, None)
            continue
        if spec.raw:  # ISO-TP frames: passed through at any DLC 1..8
            ok = 0 < len(data) <= spec.length
            assert result == (spec.frame_type(data) if ok else Rejected(arbitration_id, Rejection.WRONG_DLC, spec.name))
            continue
        if len(data) != spec.length:
            assert result.reason is Rejection.WRONG_DLC  # type: ignore[union-attr]
            continue
        if spec.e2e is None:
            continue
        counter = data[1] & 0x0F
        crc_ok = check_profile2_crc(data[:8], spec.e2e.data_ids[counter])
        # the first good frame sets the reference and is accepted (INITIAL)
        follows = arbitration_id not in reference or counter == (reference[arbitration_id] + 1) % 16
        if crc_ok:
            reference[arbitration_id] = counter
        if not isinstance(result, Rejected):
            assert crc_ok and follows
            assert type(result) is spec.frame_type
        elif crc_ok and follows:
            assert result.reason is Rejection.OUT_OF_RANGE


@given(arbitration_id=st.integers(0, 0x1FFFFFFF), extended=st.booleans(),
       data=st.binary(max_size=64))
def test_stateless_decode_never_raises(arbitration_id: int, extended: bool, data: bytes) -> None:
    result = CODEC.decode(arbitration_id, data, is_extended_id=extended)
    assert isinstance(result, (Rejected, *MESSAGE_TYPES))


# --- raw messages (ISO-TP frames) -------------------------------------------------------


def test_raw_messages_are_the_uds_pair() -> None:
    assert sorted(RAW_SPECS) == ["UdsRequest", "UdsResponse"]
    assert all(s.e2e is None and s.fields == () for s in RAW_SPECS.values())


@pytest.mark.parametrize("name", ["UdsRequest", "UdsResponse"])
@given(pdu=st.binary(min_size=1, max_size=8))
def test_raw_pdus_pass_through_at_any_dlc(name: str, pdu: bytes) -> None:
    spec = RAW_SPECS[name]
    arbitration_id, data = CODEC.encode(spec.frame_type(pdu))
    assert (arbitration_id, data) == (spec.frame_id, pdu)
    assert CODEC.decode(arbitration_id, data) == spec.frame_type(pdu)
    assert CODEC.receiver().receive(arbitration_id, data) == spec.frame_type(pdu)
    if len(pdu) == 8:  # the same bytes as cantools' one 64-bit signal
        assert spec.message.decode(pdu)[f"{name}_Pdu"] == int.from_bytes(pdu, "little")


def test_raw_pdu_of_no_or_too_many_bytes() -> None:
    spec = RAW_SPECS["UdsRequest"]
    for bad in (b"", bytes(9)):
        with pytest.raises(ValueError):
            spec.encode(spec.frame_type(bad))
        assert CODEC.decode(spec.frame_id, bad) == Rejected(spec.frame_id, Rejection.WRONG_DLC, "UdsRequest")
        assert CODEC.receiver().receive(spec.frame_id, bad).reason is Rejection.WRONG_DLC


def test_raw_message_layout_is_checked() -> None:
    db = cantools.database.load_file(str(DBC_PATH), strict=True)
    msg = db.get_message_by_name("UdsRequest")
    msg.signals[0].length = 32
    with pytest.raises(LayoutError, match="UdsRequest_Pdu"):
        MessageSpec(msg, SPECS_ALL["UdsRequest"].frame_type)


SPECS_ALL = {s.name: s for s in CODEC.specs}


# --- python-can helper --------------------------------------------------------------------


def test_to_message_and_receive_message() -> None:
    speed = quantise("VehicleSpeedRef", "VehicleSpeedRefMeas", 27.778)
    ok = RefSensorStatus.OK
    arbitration_id, data = CODEC.encode(VehicleSpeedRef(3, ok, 17, speed))
    msg = to_message(arbitration_id, data)
    assert isinstance(msg, can.Message)
    assert (msg.arbitration_id, msg.is_extended_id, msg.dlc, bytes(msg.data)) == (
        0x0B1, False, 16, data
    )
    assert msg.is_fd and msg.bitrate_switch  # the secured messages are CAN FD frames
    rx = CODEC.receiver(accept=(VehicleSpeedRef,))
    assert rx.receive_message(msg) == VehicleSpeedRef(3, ok, 17, speed)
    nxt = to_message(*CODEC.encode(VehicleSpeedRef(4, ok, 18, speed)))
    assert rx.receive_message(nxt) == VehicleSpeedRef(4, ok, 18, speed)
    assert rx.receive_message(can.Message(arbitration_id=0xB1, is_error_frame=True)) is None
    assert rx.receive_message(can.Message(arbitration_id=0xB1, is_remote_frame=True)) is None


# --- the DBC and the Python types are checked against each other --------------------------


def _codec_of(text: str) -> Codec:
    return Codec(cantools.database.load_string(text, database_format="dbc", strict=True))


def test_codec_refuses_a_dbc_that_disagrees_with_the_types() -> None:
    text = DBC_PATH.read_text()
    assert _codec_of(text).spec(WheelSpeed).frame_id == 0x0B0
    with pytest.raises(LayoutError):
        _codec_of(text.replace("BrakeDemand", "BrakeDemandX"))
    with pytest.raises(LayoutError):
        _codec_of(text.replace('2 "FALLBACK"', '2 "DEGRADED"'))
    with pytest.raises(LayoutError):
        _codec_of(text.replace("BO_ 1280 PlantTruth", "BO_ 1280 PlantTruthX"))
    with pytest.raises(LayoutError):
        _codec_of(text.replace("WheelSpeedMeas : 32|16@1+", "WheelSpeedMeas : 39|16@0+"))


def test_plant_truth_round_trips_quantised_values() -> None:
    names = [f.signal.name for f in SPECS["PlantTruth"].fields]
    values = [quantise("PlantTruth", n, v) for n, v in zip(names, (27.5, 91.67, -0.1234, 0.85, 1201))]
    truth = PlantTruth(*values)
    assert CODEC.decode(*CODEC.encode(truth)) == truth
    assert truth.brake_torque_applied == 1200.0
    assert load_database() is CODEC.db


def test_a_range_narrower_than_the_bits_is_checked_on_decode() -> None:
    text = DBC_PATH.read_text().replace("(0.01,0) [0|81.91]", "(0.01,0) [0|80]")
    spec = _codec_of(text).spec(EcuStatus)
    status = EcuStatus(95.0, 0.0, 0.0, 0.0, EcuMode.PASSIVE, FaultFlag.NONE, 0)
    assert spec.decode(spec.encode(status)).vehicle_speed_est == 8000 * 0.01  # saturated
    over = (8100).to_bytes(2, "little") + bytes(6)  # 81.00 m/s: fits the bits, not the range
    assert spec.decode(over) == Rejected(0x400, Rejection.OUT_OF_RANGE, "EcuStatus")
