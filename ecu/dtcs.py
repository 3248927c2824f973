"""The ECU's diagnostic trouble codes: each fault kind of its fault memory
(``ecu.diagnostics.FaultMemory``) with its DTC number, and the frame-rejection reasons it
counts. The UDS server (``ecu.uds``) reports them; the diagnostic board
(``ecu.diag_board``) carries their records to it. README, "Diagnostics (UDS)".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import dbc


@dataclass(frozen=True)
class Dtc:
    """A DTC: 3 bytes, SAE J2012 style (letter and 4 digits, then the failure type byte)."""

    number: int
    fault: str  # the fault memory's name of the fault kind
    description: str
    flag: dbc.FaultFlag | None = None  # the fault flag of a fault that holds the ECU in fallback

    @property
    def code(self) -> str:
        """``C1020-64``: P/C/B/U from the top two bits, then four digits and the failure type."""
        n = self.number
        return f"{'PCBU'[n >> 22]}{(n >> 20) & 3}{(n >> 8) & 0xFFF:03X}-{n & 0xFF:02X}"


_F = dbc.FaultFlag
# Chassis (C1xxx) for the wheel-speed signal and the ECU, network (U1xxx) for frames. Failure
# type bytes (SAE J2012-DA): 29 signal invalid, 2A stuck in range, 64 plausibility failure,
# 81 invalid serial data, 82 alive or sequence counter wrong, 83 protection value (CRC)
# wrong, 86 signal invalid, 87 missing message, 8F erratic, 92 performance.
DTCS: Final[tuple[Dtc, ...]] = (
    Dtc(0x502029, "SENSOR_DROPOUT", "wheel-speed sensor drop-out (no tooth edges)", _F.SENSOR_DROPOUT),
    Dtc(0x50202A, "SENSOR_STUCK", "wheel-speed signal stuck while the braked wheel turns", _F.SENSOR_FAULT),
    Dtc(0x502064, "SENSOR_IMPLAUSIBLE", "wheel-speed signal implausible (beyond the wheel's acceleration)",
        _F.SENSOR_FAULT),  # fmt: skip
    Dtc(0x504092, "DEADLINE_MISS", "BrakeCmd sent after the period's deadline"),
    Dtc(0xD01087, "WHEEL_SPEED_TIMEOUT", "WheelSpeed missing for the timeout", _F.WHEEL_SPEED_TIMEOUT),
    Dtc(0xD01187, "LOST_FRAMES", "WheelSpeed periods missing from the sequence"),
    Dtc(0xD01081, "WRONG_DLC", "frame of a known message with a wrong DLC"),
    Dtc(0xD01082, "REPEATED_COUNTER", "E2E alive counter repeated"),
    Dtc(0xD01182, "SKIPPED_COUNTER", "E2E alive counter skipped"),
    Dtc(0xD01083, "BAD_CRC", "E2E CRC wrong"),
    Dtc(0xD01086, "OUT_OF_RANGE", "signal value out of range or not in its value table"),
    Dtc(0xD02081, "UNKNOWN_ID", "frame with an identifier not in the bus contract"),
    Dtc(0xD0308F, "ERROR_FRAME", "CAN error frames on the bus"),
    # SecOC (U1011: a secured message) and the ECU's own handling of its input
    Dtc(0xD01183, "BAD_MAC", "SecOC authenticator wrong: a frame forged without the key, or corrupted"),
    Dtc(0xD01282, "STALE_FRESHNESS", "SecOC freshness not newer than the last accepted: a replay"),
    Dtc(0x504192, "STALE_DROPPED", "WheelSpeed frames dropped unanswered: the ECU fell behind and answered the newest"),
    Dtc(0xD02181, "BENCH_REFUSED", "BenchControl command refused in the node's state (dbc.bench_rules)"),
)
DTC_BY_NUMBER: Final = {d.number: d for d in DTCS}
DTC_FAULTS: Final = tuple(d.fault for d in DTCS)
# the frame-rejection reasons counted per reason (DID 0x0201)
REASONS: Final = ("UNKNOWN_ID", "WRONG_DLC", "BAD_CRC", "REPEATED_COUNTER", "SKIPPED_COUNTER", "OUT_OF_RANGE")
