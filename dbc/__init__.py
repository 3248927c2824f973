"""The abs-bench bus contract: ``abs_bench.dbc`` and its Python codec.

Both nodes (``ecu`` and ``plant_emulator``) import this package and never each other.
See ``dbc/README.md`` for the message table, the E2E data IDs and the rejection rules.
"""

from .native import use_compiled

__path__ = use_compiled(__name__, __path__)  # the mypyc build, when fresh (dbc/native.py)

from .bus import BusOpenError, open_bus
from .rawcan import ERROR, EXTENDED, FD, REMOTE, CanFrame, FrameIO, frame_of, message_of
from .sequence import SEQ_MODULO, seq_step, unwrap
from .record import Column, RowRecorder, read_record
from .codec import (
    Codec,
    MessageSpec,
    Receiver,
    Rejected,
    Rejection,
    Transmitter,
    frame_id,
    get_codec,
    quantise,
    to_message,
)
from .database import DBC_PATH, cycle_time_ms, e2e_data_ids, load_database, send_type
from .e2e import E2EStatus, P2Checker, Profile2, check_counter, reference_crc
from .layout import LayoutError
from .secoc import KeyFileError, SecOC, SecOCStatus, keygen, load_key, wall_clock_us
from .messages import (
    MESSAGE_TYPES,
    BenchCommand,
    BenchControl,
    BenchMode,
    BenchReason,
    BrakeCmd,
    EcuDiag,
    IdsKind,
    EcuMode,
    EcuStatus,
    FaultFlag,
    Frame,
    PlantTruth,
    RefSensorStatus,
    SensorStatus,
    VehicleSpeedRef,
    WheelSpeed,
)

__all__ = [
    "CanFrame",
    "ERROR",
    "EXTENDED",
    "FD",
    "REMOTE",
    "FrameIO",
    "SEQ_MODULO",
    "frame_id",
    "frame_of",
    "message_of",
    "seq_step",
    "unwrap",
    "BusOpenError",
    "Column",
    "RowRecorder",
    "read_record",
    "open_bus",
    "DBC_PATH",
    "MESSAGE_TYPES",
    "BenchCommand",
    "BenchControl",
    "BenchMode",
    "BenchReason",
    "IdsKind",
    "KeyFileError",
    "SecOC",
    "SecOCStatus",
    "Transmitter",
    "keygen",
    "load_key",
    "wall_clock_us",
    "BrakeCmd",
    "Codec",
    "E2EStatus",
    "EcuDiag",
    "EcuMode",
    "EcuStatus",
    "FaultFlag",
    "Frame",
    "LayoutError",
    "MessageSpec",
    "P2Checker",
    "PlantTruth",
    "Profile2",
    "Receiver",
    "RefSensorStatus",
    "Rejected",
    "Rejection",
    "SensorStatus",
    "VehicleSpeedRef",
    "WheelSpeed",
    "check_counter",
    "cycle_time_ms",
    "e2e_data_ids",
    "get_codec",
    "load_database",
    "quantise",
    "reference_crc",
    "send_type",
    "to_message",
]
