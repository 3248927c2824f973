"""Python types of the bus contract: one NamedTuple per DBC message, enums for value tables.

These are declarations only; the DBC stays the source of truth. When the codec is built
(:mod:`dbc.codec`) every class here is checked against ``abs_bench.dbc``: the class name
must be a message name, its fields must be exactly the message's signals (minus the E2E
CRC, which the codec owns), and every enum must equal the signal's VAL_ table. A change
on one side without the other fails at load time, not on the bus.

Field names are the signal names with the ``<Message>_`` prefix removed, in snake_case
(``WheelSpeed_Seq`` -> ``seq``, ``WheelSpeedMeas`` -> ``wheel_speed_meas``). The field
annotation tells the codec how to treat the signal:

* ``float``: physical value; encode rounds to the resolution and saturates at min/max.
* ``int``: counter, sequence number or count; encode keeps the low bits (wraps).
* an ``IntEnum``: must be a value of the VAL_ table; decode rejects undefined values.
* an ``IntFlag``: a bitfield, every bit pattern is valid.
* ``bytes`` (the one field ``pdu``): a raw frame (the ISO-TP frames of UDS), passed
  through as it came: no E2E, no signal decoding, DLC 1 to 8.
"""

from __future__ import annotations

import enum
from typing import NamedTuple, Union


class SensorStatus(enum.IntEnum):
    """WheelSpeed.SensorStatus: state of the wheel speed sensor."""

    OK = 0
    DROPOUT = 1  # no tooth edge within the period (low wheel speed); the value is the last valid one
    FAULT = 2


class RefSensorStatus(enum.IntEnum):
    """VehicleSpeedRef.RefSensorStatus: state of the optical reference speed sensor."""

    OK = 0
    DROPOUT = 1
    FAULT = 2
    NOT_AVAILABLE = 3  # the scenario has no reference sensor


class EcuMode(enum.IntEnum):
    """BrakeCmd.EcuMode and EcuStatus.EcuStatus_EcuMode."""

    PASSIVE = 0  # the ECU passes the driver's demand through
    ABS_ACTIVE = 1  # slip control is limiting the torque
    FALLBACK = 2  # degraded: a fault forced a conservative strategy


class BenchCommand(enum.IntEnum):
    """BenchControl.BenchCommand."""

    NONE = 0
    START = 1
    STOP = 2
    RESET = 3


class BenchMode(enum.IntEnum):
    """BenchControl.BenchMode."""

    REALTIME = 0  # both nodes run on the wall clock
    LOCKSTEP = 1  # the plant advances one period per received BrakeCmd


class BenchReason(enum.IntEnum):
    """BenchControl.BenchReason: why a command was sent (a node logs every STOP and RESET with it)."""

    UNSPECIFIED = 0
    RUN_COMPLETE = 1  # abs-bench ends a run normally: the plant has finished
    INTERRUPTED = 2  # Ctrl-C or SIGTERM of the bench
    NODE_FAILED = 3  # another node failed
    OPERATOR = 4  # sent by hand


class IdsKind(enum.IntEnum):
    """EcuDiag.IdsLastKind: what the intrusion detection noticed (dbc/intrusion.py)."""

    NONE = 0
    TOO_FAST = 1  # a periodic identifier arriving faster than its DBC cycle time
    COUNTER_CLASH = 2  # two frames with the same E2E counter and different data
    AUTH_BURST = 3  # authenticated frames failing in a burst


class FaultFlag(enum.IntFlag):
    """Bits of EcuStatus.FaultFlags and BrakeCmd.EcuFaultFlags (documented in the DBC comment)."""

    NONE = 0
    WHEEL_SPEED_TIMEOUT = 1 << 0
    BAD_CRC = 1 << 1
    BAD_COUNTER = 1 << 2
    BAD_DLC = 1 << 3
    SENSOR_DROPOUT = 1 << 4
    OBSERVER_DIVERGED = 1 << 5
    SENSOR_FAULT = 1 << 6
    DEADLINE_MISS = 1 << 7


class WheelSpeed(NamedTuple):
    """PLANT -> ECU, 1 ms, E2E P2. Wheel speed measurement and driver demand of one period."""

    counter: int  # E2E alive counter 0..15
    sensor_status: SensorStatus
    seq: int  # period sequence number, wraps at 2**16
    wheel_speed_meas: float  # rad/s
    brake_demand: float  # N m


class VehicleSpeedRef(NamedTuple):
    """PLANT -> ECU, 1 ms, E2E P2. Optical reference ground speed (full-state feedback only)."""

    counter: int
    ref_sensor_status: RefSensorStatus
    seq: int  # the WheelSpeed seq of the same period
    vehicle_speed_ref_meas: float  # m/s


class BrakeCmd(NamedTuple):
    """ECU -> PLANT, once per accepted WheelSpeed, E2E P2."""

    counter: int
    ecu_mode: EcuMode
    seq: int  # the WheelSpeed seq this command answers
    brake_torque_req: float  # N m
    ecu_fault_flags: FaultFlag


class BenchControl(NamedTuple):
    """BENCH -> all, event."""

    bench_command: BenchCommand
    bench_mode: BenchMode
    bench_cmd_seq: int
    scenario_id: int
    bench_reason: BenchReason = BenchReason.UNSPECIFIED


class EcuStatus(NamedTuple):
    """ECU -> all, 10 ms, informational."""

    vehicle_speed_est: float  # m/s
    slip_est: float
    slip_target: float
    sliding_var: float  # s = slip_est - slip_target
    ecu_mode: EcuMode
    fault_flags: FaultFlag
    rejected_frames: int  # wrapping total


class EcuDiag(NamedTuple):
    """ECU -> all, 10 ms: wrapping per-reason counts of rejected frames since start."""

    rej_unknown_id: int
    rej_wrong_dlc: int
    rej_bad_crc: int
    rej_repeated_counter: int
    rej_skipped_counter: int
    rej_out_of_range: int
    wheel_speed_timeouts: int
    late_periods: int
    rej_bad_mac: int = 0
    rej_stale_freshness: int = 0
    rej_bench_rule: int = 0
    stale_dropped: int = 0
    ids_events: int = 0
    ids_last_id: int = 0
    ids_last_kind: IdsKind = IdsKind.NONE


class PlantTruth(NamedTuple):
    """PLANT -> all, 10 ms, logging only (the ECU never reads it)."""

    vehicle_speed_true: float  # m/s
    wheel_speed_true: float  # rad/s
    slip_true: float
    road_mu_peak: float
    brake_torque_applied: float  # N m


class UdsRequest(NamedTuple):
    """TESTER -> ECU, event: one ISO-TP frame (ISO 15765-2) of a UDS request, raw."""

    pdu: bytes  # protocol control information and data, byte 0 first; 1..8 bytes


class UdsResponse(NamedTuple):
    """ECU -> TESTER, event: one ISO-TP frame of a UDS response, raw (padded to 8 bytes)."""

    pdu: bytes


Frame = Union[WheelSpeed, VehicleSpeedRef, BrakeCmd, BenchControl, EcuStatus, EcuDiag, PlantTruth, UdsRequest,
              UdsResponse]  # fmt: skip

# Every message of the DBC has exactly one class here (checked when the codec is built).
MESSAGE_TYPES: tuple[type, ...] = (
    WheelSpeed,
    VehicleSpeedRef,
    BrakeCmd,
    BenchControl,
    EcuStatus,
    EcuDiag,
    PlantTruth,
    UdsRequest,
    UdsResponse,
)
