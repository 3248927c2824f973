"""E2E profile 2: the table CRC equals cantools', and the receiver's counter rule."""

from __future__ import annotations

import pytest
from cantools.autosar.end_to_end import (
    apply_profile2_crc,
    check_profile2_crc,
    compute_profile2_crc,
)
from hypothesis import given
from hypothesis import strategies as st

from dbc import E2EStatus, P2Checker, Profile2, check_counter, e2e_data_ids, load_database

DATA_IDS = {
    m.name: ids for m in load_database().messages if (ids := e2e_data_ids(m)) is not None
}
PROFILES = {name: Profile2(ids) for name, ids in DATA_IDS.items()}
payloads = st.binary(min_size=8, max_size=8)


def test_data_id_lists() -> None:
    assert DATA_IDS == {
        "WheelSpeed": tuple(range(0x10, 0x20)),
        "VehicleSpeedRef": tuple(range(0x20, 0x30)),
        "BrakeCmd": tuple(range(0x30, 0x40)),
    }


@given(name=st.sampled_from(sorted(PROFILES)), payload=payloads)
def test_table_crc_equals_cantools(name: str, payload: bytes) -> None:
    data_id = DATA_IDS[name][payload[1] & 0x0F]
    profile = PROFILES[name]
    assert profile.crc(payload) == compute_profile2_crc(payload, data_id)
    protected = profile.protect(payload)
    assert bytearray(protected) == apply_profile2_crc(payload, data_id)
    assert check_profile2_crc(protected, data_id) is True
    assert profile.crc_ok(protected)


@given(payload=payloads, data_id=st.integers(0, 255))
def test_table_crc_for_any_data_id(payload: bytes, data_id: int) -> None:
    profile = Profile2([data_id] * 16)
    assert profile.crc(payload) == compute_profile2_crc(payload, data_id)


@given(name=st.sampled_from(sorted(PROFILES)), payload=payloads, bit=st.integers(0, 63))
def test_any_flipped_bit_fails_the_crc(name: str, payload: bytes, bit: int) -> None:
    profile = PROFILES[name]
    good = bytearray(profile.protect(payload))
    good[bit // 8] ^= 1 << (bit % 8)
    assert not profile.crc_ok(good)


def test_a_payload_under_another_messages_data_ids_fails() -> None:
    frame = PROFILES["WheelSpeed"].protect(bytes([0, 0x03, 1, 2, 3, 4, 5, 6]))
    assert not PROFILES["BrakeCmd"].crc_ok(frame)
    assert not PROFILES["VehicleSpeedRef"].crc_ok(frame)


def test_profile_needs_16_data_ids() -> None:
    with pytest.raises(ValueError):
        Profile2([1, 2, 3])
    with pytest.raises(ValueError):
        Profile2([256] * 16)
    with pytest.raises(ValueError):
        PROFILES["WheelSpeed"].protect(b"\x00\x01")


@pytest.mark.parametrize(
    ("reference", "counter", "status"),
    [
        (None, 7, E2EStatus.INITIAL),
        (3, 4, E2EStatus.OK),
        (15, 0, E2EStatus.OK),  # wrap
        (4, 4, E2EStatus.REPEATED),
        (4, 6, E2EStatus.WRONGSEQUENCE),
        (4, 3, E2EStatus.WRONGSEQUENCE),  # going back is a skip of 15
        (14, 1, E2EStatus.WRONGSEQUENCE),  # skip across the wrap
    ],
)
def test_counter_transitions(reference: int | None, counter: int, status: E2EStatus) -> None:
    assert check_counter(reference, counter) == (status, counter)


def _frame(profile: Profile2, counter: int, body: int = 0) -> bytes:
    return profile.protect(bytes([0, counter, body, 0, 0, 0, 0, 0]))


def _run(counters: list[int | None]) -> list[E2EStatus]:
    """Feed frames with these counters (None = a frame with a bad CRC) to a new checker."""
    profile = PROFILES["WheelSpeed"]
    checker = P2Checker(profile)
    out = []
    for c in counters:
        if c is None:
            bad = bytearray(_frame(profile, 0))
            bad[0] ^= 0xFF
            out.append(checker.check(bad))
        else:
            out.append(checker.check(_frame(profile, c)))
    return out


OK, INIT, REP, SEQ, CRC = (
    E2EStatus.OK, E2EStatus.INITIAL, E2EStatus.REPEATED, E2EStatus.WRONGSEQUENCE,
    E2EStatus.WRONGCRC,
)


def test_first_frame_only_synchronises() -> None:
    assert _run([5, 6, 7]) == [INIT, OK, OK]


def test_wrap_15_to_0() -> None:
    assert _run([14, 15, 0, 1]) == [INIT, OK, OK, OK]


def test_repeated_counter_is_rejected_and_costs_no_further_period() -> None:
    assert _run([1, 2, 2, 3]) == [INIT, OK, REP, OK]


def test_lost_frame_rejects_the_next_one_then_resyncs() -> None:
    # 3 was lost: 4 skips and is rejected but becomes the reference, 5 follows it
    assert _run([1, 2, 4, 5, 6]) == [INIT, OK, SEQ, OK, OK]


def test_bad_crc_leaves_the_state_untouched() -> None:
    # the corrupted frame (would have been 3) is dropped; 4 is then a skip
    assert _run([1, 2, None, 4, 5]) == [INIT, OK, CRC, SEQ, OK]
    assert _run([1, 2, None, 3]) == [INIT, OK, CRC, OK]


def test_reset_forgets_the_reference() -> None:
    profile = PROFILES["WheelSpeed"]
    checker = P2Checker(profile)
    assert [checker.check(_frame(profile, c)) for c in (1, 2)] == [INIT, OK]
    checker.reset()
    assert checker.reference is None
    assert [checker.check(_frame(profile, c)) for c in (3, 4)] == [INIT, OK]


@given(st.lists(st.one_of(st.none(), st.integers(0, 15)), max_size=60))
def test_accepted_exactly_when_counter_follows_the_last_good_one(
    counters: list[int | None],
) -> None:
    statuses = _run(counters)
    reference = None
    for c, status in zip(counters, statuses, strict=True):
        if c is None:
            assert status is CRC
            continue
        assert (status is OK) == (reference is not None and c == (reference + 1) % 16)
        reference = c


def test_a_gap_of_16_frames_is_invisible_so_the_ecu_resets_on_timeout() -> None:
    # 3..18 lost: 19 has counter 3 = 2 + 1 (mod 16), which a counter cannot tell apart
    assert _run([1, 2, 19 % 16]) == [INIT, OK, OK]
    profile = PROFILES["WheelSpeed"]
    checker = P2Checker(profile, reference=2)
    checker.reset()  # what the ECU does when its WheelSpeed timeout fires
    assert checker.check(_frame(profile, 3)) is INIT
