"""AUTOSAR E2E profile 2 for the bus contract: CRC (from cantools) and the receiver check.

Frame layout (profile 2, 8-byte frames): byte 0 is the CRC, the low nibble of byte 1 the
alive counter. The CRC is CRC-8H2F over bytes 1..7 followed by one data ID byte, and the
data ID depends on the counter: ``data_ids[counter]`` from a list of 16 per message. The
lists live in the DBC (attribute ``E2EDataIDList``, see :func:`dbc.database.e2e_data_ids`).

CRC: the reference is ``cantools.autosar.end_to_end.compute_profile2_crc`` called with
the data ID as an int (a DBC carries no ARXML E2E description, so the Message form
would return None). That function costs about 5 us per call in pure Python, more than
a whole cantools ``decode_message``. CRC-8H2F with fixed length is affine over GF(2):
crc(x ^ y) = crc(x) ^ crc(y) ^ crc(0). So :class:`Profile2` calls cantools once per
(byte position, byte value) at construction and then evaluates the CRC as an XOR of
table entries. No polynomial or CRC algorithm is written here; every table entry is a
cantools result, and tests compare the fast CRC with cantools on random payloads.

Receiver check: cantools only computes CRCs; the per-message counter state machine is
ours (:func:`check_counter`, :class:`P2Checker`). It follows the statuses of AUTOSAR
``E2E_P02Check`` with our stricter rule for sequence errors: a repeated or skipped counter
is rejected (MaxDeltaCounter = 1, no OKSOMELOST). The first good frame after start or
:meth:`P2Checker.reset` gets status INITIAL and is accepted: the checker only classifies,
and the codec's receiver (``dbc.codec.Receiver.receive``) accepts OK and INITIAL and
rejects every other status, so the ECU can answer the plant's very first WheelSpeed and
resynchronises at once after a timeout. The rule:

* The *reference* is the counter of the last frame with a good CRC, whatever its verdict.
* Good CRC, counter c, reference r: delta = (c - r) mod 16. delta 1: OK (accepted);
  delta 0: REPEATED; delta 2..15: WRONGSEQUENCE (both rejected). No reference yet:
  INITIAL (accepted). In every case the reference becomes c.
* Bad CRC (or wrong DLC, checked by the codec): the state is not touched.

So after a rejection the next frame whose counter follows the last received one is
accepted. Periods without accepted data: a duplicated frame costs 0 (only the
duplicate is dropped); n = 1..15 lost or corrupted frames in a row cost n + 1 (the first
good frame after the gap is rejected, as WRONGSEQUENCE or, for n = 15, as REPEATED, and
becomes the reference; the next one is accepted); start or reset costs 0 (the first frame, INITIAL,
sets the reference and is accepted). A gap of exactly 16k frames is invisible to a
counter, so the ECU must call :meth:`P2Checker.reset` when its own WheelSpeed timeout
(shorter than 16 periods) fires.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Sequence
from functools import lru_cache

from cantools.autosar.end_to_end import compute_profile2_crc

FRAME_LENGTH = 8  # classic CAN: every E2E message of the contract has 8 bytes
COUNTER_MASK = 0x0F


class E2EStatus(enum.Enum):
    """Check result per received frame (names of AUTOSAR ``E2E_P02CheckStatusType``)."""

    OK = "OK"  # CRC good, counter = reference + 1: accepted
    INITIAL = "INITIAL"  # CRC good, no reference yet (start or reset): reference taken, accepted by the receiver
    REPEATED = "REPEATED"  # CRC good, counter = reference: rejected
    WRONGSEQUENCE = "WRONGSEQUENCE"  # CRC good, counter skipped 1..14 values: rejected
    WRONGCRC = "WRONGCRC"  # CRC bad: rejected, state unchanged


def reference_crc(payload: bytes | bytearray, data_id: int) -> int:
    """Profile 2 CRC of ``payload`` (byte 0 ignored) with ``data_id``, straight from cantools."""
    crc = compute_profile2_crc(bytes(payload), data_id)
    if crc is None:
        raise ValueError("profile 2 needs at least 2 bytes")
    return crc


@lru_cache(maxsize=None)
def _position_tables() -> tuple[tuple[int, ...], ...]:
    """tables[i][b] = crc(b at byte i, zeros elsewhere) ^ crc(zeros), data ID 0; i = 1..7."""
    zero = bytes(FRAME_LENGTH)
    base = reference_crc(zero, 0)
    tables: list[tuple[int, ...]] = [()]  # byte 0 holds the CRC and is not covered
    for i in range(1, FRAME_LENGTH):
        row = []
        for b in range(256):
            payload = bytearray(zero)
            payload[i] = b
            row.append(reference_crc(payload, 0) ^ base)
        tables.append(tuple(row))
    return tuple(tables)


def _make_crc(k: tuple[int, ...]) -> Callable[[bytes | bytearray], int]:
    """The table CRC for per-counter constants ``k``; tables are bound as locals for speed."""
    _, t1, t2, t3, t4, t5, t6, t7 = _position_tables()

    def crc(payload: bytes | bytearray) -> int:
        """The CRC byte for an 8-byte payload (its byte 0 is ignored); equals :func:`reference_crc`."""
        b1 = payload[1]
        return (
            k[b1 & 0x0F]
            ^ t1[b1]
            ^ t2[payload[2]]
            ^ t3[payload[3]]
            ^ t4[payload[4]]
            ^ t5[payload[5]]
            ^ t6[payload[6]]
            ^ t7[payload[7]]
        )

    return crc


class Profile2:
    """E2E profile 2 CRC of one message: 16 data IDs, fast table evaluation of cantools' CRC.

    ``crc(payload) -> int`` is the CRC byte of an 8-byte payload (byte 0 ignored).
    """

    __slots__ = ("data_ids", "crc")

    def __init__(self, data_ids: Sequence[int]) -> None:
        if len(data_ids) != 16 or not all(0 <= d <= 0xFF for d in data_ids):
            raise ValueError("profile 2 needs 16 data IDs in 0..255, one per counter value")
        self.data_ids: tuple[int, ...] = tuple(data_ids)
        zero = bytes(FRAME_LENGTH)
        # k[counter] = CRC of an all-zero payload with that counter's data ID; the
        # counter's own bits in byte 1 are added by the byte-1 table.
        k = tuple(reference_crc(zero, data_id) for data_id in self.data_ids)
        self.crc: Callable[[bytes | bytearray], int] = _make_crc(k)

    def crc_ok(self, data: bytes | bytearray) -> bool:
        """True if byte 0 of an 8-byte frame is its profile 2 CRC."""
        return self.crc(data) == data[0]

    def protect(self, payload: bytes | bytearray) -> bytes:
        """The payload with its CRC written into byte 0 (the counter must already be in byte 1)."""
        if len(payload) != FRAME_LENGTH:
            raise ValueError(f"profile 2 frames of this contract have {FRAME_LENGTH} bytes")
        return bytes((self.crc(payload),)) + bytes(payload[1:])


# Enum members as module constants: attribute access on an Enum class costs ~100 ns.
_OK, _INITIAL, _REPEATED, _WRONGSEQUENCE, _WRONGCRC = (
    E2EStatus.OK, E2EStatus.INITIAL, E2EStatus.REPEATED, E2EStatus.WRONGSEQUENCE, E2EStatus.WRONGCRC
)


def check_counter(reference: int | None, counter: int) -> tuple[E2EStatus, int]:
    """The counter transition of a frame with a good CRC: (status, new reference). Pure."""
    if reference is None:
        return _INITIAL, counter
    delta = (counter - reference) & COUNTER_MASK
    if delta == 1:
        return _OK, counter
    if delta == 0:
        return _REPEATED, counter
    return _WRONGSEQUENCE, counter


class P2Checker:
    """Receiver-side E2E profile 2 check of one message: CRC, then the counter rule.

    Explicit state (``reference``: the last good counter, or None), no I/O, no clock.
    """

    __slots__ = ("profile", "reference")

    def __init__(self, profile: Profile2, reference: int | None = None) -> None:
        self.profile = profile
        self.reference = reference

    def check(self, data: bytes | bytearray) -> E2EStatus:
        """Check one 8-byte frame (the caller has checked the DLC) and update the state."""
        if self.profile.crc(data) != data[0]:
            return _WRONGCRC
        status, self.reference = check_counter(self.reference, data[1] & COUNTER_MASK)
        return status

    def reset(self) -> None:
        """Forget the reference (after a reception timeout): the next good frame is INITIAL."""
        self.reference = None
