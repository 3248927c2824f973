"""The per-frame codec of both nodes: typed frames in, CAN payloads out, and back.

    codec = get_codec()
    arbitration_id, data = codec.encode(WheelSpeed(counter=3, sensor_status=SensorStatus.OK,
                                                   seq=1027, wheel_speed_meas=88.2,
                                                   brake_demand=1200.0))
    rx = codec.receiver(accept=(WheelSpeed, VehicleSpeedRef, BenchControl))
    result = rx.receive(arbitration_id, data)   # WheelSpeed | ... | Rejected | None

Decoding never raises: a frame that cannot be used comes back as :class:`Rejected` with a
typed :class:`Rejection`. Checks run in this order: identifier, DLC, E2E CRC, E2E
counter (receiver only: it needs state), value ranges. A frame with a good CRC but an
out-of-range value still advances the counter state (its sender did send that counter).

Encoding saturates physical values at the signal's min/max and wraps integer counters;
it raises ValueError only for a value no frame can carry (NaN, or an enum value outside
the VAL_ table). :func:`quantise` gives exactly what a receiver decodes after encoding.

Raw messages (a frame type whose one field is ``pdu: bytes``: the ISO-TP frames of UDS)
are passed through as they came: no E2E, no signals, any DLC from 1 to 8 (ISO-TP padding
is optional); the ISO-TP layer above checks them.

Everything here is built from the DBC at load time (see :mod:`dbc.layout`); the codec
does not import python-can except inside :func:`to_message`.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Iterable
from functools import lru_cache
from typing import TYPE_CHECKING, Any, NamedTuple, get_type_hints

from cantools.database.can import Database, Message

from .database import cycle_time_ms, e2e_data_ids, load_database, send_type
from .e2e import E2EStatus, P2Checker, Profile2, check_counter
from .secoc import SecOC, SecOCLayout, SecOCRx, SecOCStatus, SecOCTx, secoc_layout, secoc_signals
from .layout import (
    Field,
    LayoutError,
    OutOfRangeError,
    make_pack,
    make_quantise,
    make_unpack,
    message_fields,
)
from .messages import MESSAGE_TYPES, Frame

if TYPE_CHECKING:
    import can


class Rejection(enum.Enum):
    """Why a received frame was not accepted."""

    UNKNOWN_ID = "unknown identifier"  # not in the DBC (or an extended identifier)
    WRONG_DLC = "wrong DLC"
    BAD_CRC = "bad E2E CRC"
    REPEATED_COUNTER = "repeated E2E counter"
    SKIPPED_COUNTER = "skipped E2E counter"
    OUT_OF_RANGE = "value out of range or not in its value table"
    BAD_MAC = "SecOC authenticator did not verify"  # forged (no key), or corrupted past the CRC
    STALE_FRESHNESS = "SecOC freshness not newer than the last accepted, or too old"  # a replay


class Rejected(NamedTuple):
    """A received frame that was not accepted."""

    arbitration_id: int
    reason: Rejection
    message: str | None  # the DBC message name; None for an unknown identifier


_REASON_OF_STATUS = {
    E2EStatus.WRONGCRC: Rejection.BAD_CRC,
    E2EStatus.REPEATED: Rejection.REPEATED_COUNTER,
    E2EStatus.WRONGSEQUENCE: Rejection.SKIPPED_COUNTER,
}
_UNDECODABLE = (KeyError, OutOfRangeError)
_E2E_OK = E2EStatus.OK  # module constant: Enum class attribute access is slow on the hot path
# The first frame after start or reset sets the counter reference and is accepted (E2E P2's
# INITIAL): the ECU must answer the plant's very first WheelSpeed, and after a timeout the
# first good frame resynchronises at once. Its CRC has been checked all the same.
_E2E_INITIAL = E2EStatus.INITIAL
_SECOC_OK = SecOCStatus.OK
_REASON_OF_SECOC = {SecOCStatus.BAD_MAC: Rejection.BAD_MAC, SecOCStatus.STALE: Rejection.STALE_FRESHNESS}
FD_LENGTHS = (8, 12, 16, 20, 24, 32, 48, 64)  # CAN FD payload sizes above 8 bytes


class MessageSpec:
    """One DBC message: identity, timing, E2E profile and the generated pack/unpack."""

    __slots__ = (
        "message", "name", "frame_id", "length", "frame_type", "fields", "e2e",
        "cycle_time_ms", "send_type", "pack", "unpack", "secoc", "is_fd", "raw",
    )

    def __init__(self, message: Message, frame_type: type) -> None:
        self.message = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.frame_type = frame_type
        self.cycle_time_ms = cycle_time_ms(message)
        self.send_type = send_type(message)
        self.is_fd: bool = message.is_fd
        if message.is_extended_frame or (message.length not in FD_LENGTHS if message.is_fd else message.length != 8):
            raise LayoutError(f"{self.name}: the contract uses standard frames of 8 bytes (classic) or an FD size")
        data_ids = e2e_data_ids(message)
        skip: frozenset[str] = frozenset()
        self.e2e: Profile2 | None = None
        self.secoc: SecOCLayout | None = None
        self.fields: tuple[Field, ...] = ()
        self.pack: Callable[[Any], int] = _pack_raw
        self.unpack: Callable[[int], Any] = _unpack_raw(frame_type)
        self.raw: bool = get_type_hints(frame_type) == {"pdu": bytes}
        if self.raw:
            self._check_raw_layout(data_ids)
            return
        if data_ids is not None:
            self.e2e = Profile2(data_ids)
            skip = frozenset({self._check_e2e_layout()})
        self.secoc = secoc_layout(message)
        if self.secoc is not None:
            skip |= secoc_signals(message)
        self.fields = tuple(message_fields(message, frame_type, skip))
        self.pack = make_pack(list(self.fields), frame_type)
        self.unpack = make_unpack(list(self.fields), frame_type)

    def _check_raw_layout(self, data_ids: tuple[int, ...] | None) -> None:
        """A raw message is one unsigned 64-bit ``<Msg>_Pdu`` signal at 0, scale 1, no E2E."""
        sigs = [(s.name, s.start, s.length, s.is_signed, s.scale, s.offset) for s in self.message.signals]
        if data_ids is not None or sigs != [(f"{self.name}_Pdu", 0, 64, False, 1, 0)]:
            raise LayoutError(f"{self.name}: a raw message has one signal {self.name}_Pdu : 0|64@1+ (1,0), no E2E")

    def _check_e2e_layout(self) -> str:
        """Profile 2 fixes CRC = byte 0 and counter = low nibble of byte 1; returns the CRC name."""
        by_start = {(s.start, s.length): s for s in self.message.signals}
        crc, counter = by_start.get((0, 8)), by_start.get((8, 4))
        if crc is None or counter is None or not crc.name.endswith("_CRC"):
            raise LayoutError(f"{self.name}: E2E P02 needs <Msg>_CRC at 0|8 and a counter at 8|4")
        return crc.name

    def encode(self, frame: Any) -> bytes:
        """The payload of ``frame`` (CRC applied for E2E messages); a secured message's
        freshness and authenticator are left 0 (:class:`Transmitter` fills them); a raw
        message's pdu as it is, 1 to 8 bytes."""
        if self.raw:
            pdu = bytes(frame.pdu)
            if not 0 < len(pdu) <= self.length:
                raise ValueError(f"{self.name}: a pdu of {len(pdu)} bytes (1 to {self.length})")
            return pdu
        try:
            w = self.pack(frame)
        except KeyError as exc:
            raise ValueError(f"{self.name}: {exc.args[0]!r} is not in its value table") from None
        if self.e2e is not None:
            w |= self.e2e.crc(w.to_bytes(8, "little"))
        return w.to_bytes(self.length, "little")

    def decode(self, data: bytes | bytearray) -> Any:
        """Stateless decode: DLC, CRC and ranges, no counter check (for loggers and tools)."""
        if self.raw and 0 < len(data) < self.length:
            return self.frame_type(bytes(data))
        if len(data) != self.length:
            return Rejected(self.frame_id, Rejection.WRONG_DLC, self.name)
        if self.e2e is not None and not self.e2e.crc_ok(data):
            return Rejected(self.frame_id, Rejection.BAD_CRC, self.name)
        try:
            return self.unpack(int.from_bytes(data, "little"))
        except _UNDECODABLE:
            return Rejected(self.frame_id, Rejection.OUT_OF_RANGE, self.name)

    def __repr__(self) -> str:
        return f"MessageSpec({self.name}, 0x{self.frame_id:03X}, e2e={self.e2e is not None})"


class Codec:
    """All messages of the bus contract, derived once from the DBC."""

    def __init__(self, db: Database | None = None) -> None:
        self.db = db if db is not None else load_database()
        types = {t.__name__: t for t in MESSAGE_TYPES}
        names = {m.name for m in self.db.messages}
        if names != set(types):
            raise LayoutError(f"DBC messages {sorted(names)} differ from {sorted(types)}")
        self.specs: tuple[MessageSpec, ...] = tuple(
            MessageSpec(m, types[m.name]) for m in self.db.messages
        )
        self._by_id = {s.frame_id: s for s in self.specs}
        self._by_type: dict[type, MessageSpec] = {s.frame_type: s for s in self.specs}
        self._by_name = {s.name: s for s in self.specs}
        self._quantisers: dict[tuple[str, str], Callable[[Any], Any]] = {}

    def spec(self, key: str | int | type) -> MessageSpec:
        """The spec of a message by name, frame ID or frame type (KeyError if unknown)."""
        if isinstance(key, str):
            return self._by_name[key]
        if isinstance(key, int):
            return self._by_id[key]
        return self._by_type[key]

    def encode(self, frame: Frame) -> tuple[int, bytes]:
        """(arbitration ID, 8-byte payload) of a frame."""
        spec = self._by_type[type(frame)]
        return spec.frame_id, spec.encode(frame)

    def decode(
        self, arbitration_id: int, data: bytes | bytearray, is_extended_id: bool = False
    ) -> Frame | Rejected:
        """Stateless decode of any frame (no counter check). Never raises."""
        spec = None if is_extended_id else self._by_id.get(arbitration_id)
        if spec is None:
            return Rejected(arbitration_id, Rejection.UNKNOWN_ID, None)
        return spec.decode(data)  # type: ignore[no-any-return]

    def receiver(self, accept: Iterable[type] | None = None, secoc: SecOC | None = None) -> Receiver:
        """A stateful receiver for the frame types one node reads (default: all); with
        ``secoc`` every secured message is verified (without: its trailer is ignored)."""
        return Receiver(self, accept, secoc)

    def transmitter(self, secoc: SecOC | None) -> Transmitter:
        """The sending side: ``encode`` with the SecOC freshness and authenticator filled in."""
        return Transmitter(self, secoc)

    def quantise(self, message_name: str, signal_name: str, value: float) -> float:
        """The value of a signal as a receiver decodes it after this codec encoded it."""
        fn = self._quantisers.get((message_name, signal_name))
        if fn is None:
            spec = self._by_name[message_name]
            field = next((f for f in spec.fields if f.signal.name == signal_name), None)
            if field is None:
                raise KeyError(f"{message_name} has no encodable signal {signal_name!r}")
            q = make_quantise(field)
            # numpy scalars: round() of a numpy 1.x float is not an int; float() is exact
            fn = _of_float(q) if field.kind == "float" else q
            self._quantisers[(message_name, signal_name)] = fn
        try:
            return float(fn(value))
        except KeyError:
            raise ValueError(f"{value!r} is not in the value table of {signal_name}") from None


class Receiver:
    """Per-node receive path: decode plus one E2E :class:`P2Checker` per E2E message.

    Frames of DBC messages outside ``accept`` are ignored (``None``); identifiers not in
    the DBC are rejected as UNKNOWN_ID. Pure: no I/O, no clock.
    """

    __slots__ = ("_entries", "_ignored", "_checkers", "_clock", "_auth")

    def __init__(self, codec: Codec, accept: Iterable[type] | None = None, secoc: SecOC | None = None) -> None:
        wanted = set(codec._by_type) if accept is None else set(accept)
        unknown = wanted - set(codec._by_type)
        if unknown:
            raise KeyError(f"not a message of the contract: {sorted(t.__name__ for t in unknown)}")
        self._checkers: dict[type, P2Checker] = {}
        # per identifier: (spec, E2E checker, SecOC receiver); tuples keep the hot path to local loads
        self._entries: dict[int, tuple[MessageSpec, P2Checker | None, SecOCRx | None]] = {}
        self._clock = None if secoc is None else secoc.clock_us
        self._auth: dict[type, SecOCRx] = {}
        for spec in codec.specs:
            if spec.frame_type not in wanted:
                continue
            checker = None if spec.e2e is None else P2Checker(spec.e2e)
            if checker is not None:
                self._checkers[spec.frame_type] = checker
            auth = None if secoc is None or spec.secoc is None else secoc.rx(spec.secoc)
            if auth is not None:
                self._auth[spec.frame_type] = auth
            self._entries[spec.frame_id] = (spec, checker, auth)
        self._ignored = frozenset(s.frame_id for s in codec.specs) - set(self._entries)

    def receive(
        self, arbitration_id: int, data: bytes | bytearray, is_extended_id: bool = False, now_us: int | None = None
    ) -> Frame | Rejected | None:
        """Check and decode one received data frame. Never raises. ``now_us``: the freshness
        clock's time at receipt (the nodes' drivers give it: a node reads no clock), else
        the SecOC clock's now.

        Order: identifier, length, E2E CRC, SecOC (authenticator, then freshness), E2E
        counter, ranges. A frame that fails the CRC or SecOC moves neither the counter
        nor the freshness reference, so a forged frame cannot push out genuine ones.
        """
        entry = self._entries.get(arbitration_id)
        if entry is None or is_extended_id:
            if not is_extended_id and arbitration_id in self._ignored:
                return None
            return Rejected(arbitration_id, Rejection.UNKNOWN_ID, None)
        spec, checker, auth = entry
        if len(data) != spec.length:
            if spec.raw and 0 < len(data) < 8:  # an ISO-TP frame without padding
                return spec.frame_type(bytes(data))  # type: ignore[no-any-return]
            return Rejected(arbitration_id, Rejection.WRONG_DLC, spec.name)
        if checker is not None and checker.profile.crc(data) != data[0]:
            return Rejected(arbitration_id, Rejection.BAD_CRC, spec.name)
        if auth is not None:
            if now_us is None:
                clock = self._clock
                assert clock is not None
                now_us = clock()
            verdict = auth.check(data, now_us)
            if verdict is not _SECOC_OK:
                return Rejected(arbitration_id, _REASON_OF_SECOC[verdict], spec.name)
        if checker is not None:
            status, checker.reference = check_counter(checker.reference, data[1] & 0x0F)
            if status is not _E2E_OK and status is not _E2E_INITIAL:
                return Rejected(arbitration_id, _REASON_OF_STATUS[status], spec.name)
        try:
            return spec.unpack(int.from_bytes(data, "little"))  # type: ignore[no-any-return]
        except _UNDECODABLE:
            return Rejected(arbitration_id, Rejection.OUT_OF_RANGE, spec.name)

    def receive_message(self, msg: can.Message) -> Frame | Rejected | None:
        """:meth:`receive` for a python-can message; error and remote frames are ignored."""
        if msg.is_error_frame or msg.is_remote_frame:
            return None
        return self.receive(msg.arbitration_id, msg.data, msg.is_extended_id)

    def freshness(self, frame_type: type) -> int:
        """The last accepted SecOC freshness of a message (its sender's send time in us), 0 if none."""
        auth = self._auth.get(frame_type)
        return 0 if auth is None or auth.reference is None else auth.reference

    def checker(self, frame_type: type) -> P2Checker:
        """The E2E state of one message (KeyError if it is not an accepted E2E message)."""
        return self._checkers[frame_type]

    def reset(self, frame_type: type | None = None) -> None:
        """Forget the E2E counter reference of one message (or all), e.g. after a timeout."""
        for t, checker in self._checkers.items():
            if frame_type is None or t is frame_type:
                checker.reset()


class Transmitter:
    """A node's sending side: :meth:`Codec.encode` plus, for secured messages, the SecOC
    freshness and truncated authenticator (one :class:`dbc.secoc.SecOCTx` per data ID).
    Without ``secoc`` the trailer stays 0: the unauthenticated baseline of the benchmark."""

    __slots__ = ("codec", "_by_type", "_clock")

    def __init__(self, codec: Codec, secoc: SecOC | None) -> None:
        self.codec = codec
        self._clock = None if secoc is None else secoc.clock_us
        self._by_type: dict[type, tuple[MessageSpec, SecOCTx | None]] = {
            s.frame_type: (s, None if secoc is None or s.secoc is None else secoc.tx(s.secoc)) for s in codec.specs
        }

    def encode(self, frame: Frame, now_us: int = 0) -> tuple[int, bytes]:
        """(arbitration ID, payload) of a frame, authenticated if its message is secured;
        ``now_us``: when it will be sent (its freshness), default the SecOC clock's now."""
        spec, tx = self._by_type[type(frame)]
        data = spec.encode(frame)
        if tx is not None:
            if not now_us:
                clock = self._clock
                assert clock is not None
                now_us = clock()
            data = tx.protect(data, now_us)
        return spec.frame_id, data


def _of_float(q: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """``q`` taking any number as a Python float first."""

    def quantise_float(v: Any) -> Any:
        return q(float(v))

    return quantise_float


@lru_cache(maxsize=1)
def get_codec() -> Codec:
    """The codec of the packaged DBC, built once per process."""
    return Codec()


def frame_id(message: str | type) -> int:
    """The arbitration ID of a message of the contract, by name or frame type, as the DBC gives it."""
    return get_codec().spec(message).frame_id


def quantise(message_name: str, signal_name: str, value: float) -> float:
    """``value`` as the receiver decodes it after encoding: rounded to the signal's
    resolution and saturated at its min/max. Equal to encode -> decode through the codec,
    so the offline simulation sees the numbers the bus would carry.

    >>> quantise("WheelSpeed", "WheelSpeedMeas", 88.2024)
    88.2
    """
    return get_codec().quantise(message_name, signal_name, value)


def _pack_raw(frame: Any) -> int:
    return int.from_bytes(frame.pdu, "little")


def _unpack_raw(frame_type: type) -> Callable[[int], Any]:
    """A raw message's 8 bytes back as its frame (``pdu``, byte 0 first)."""

    def unpack(w: int) -> Any:
        return frame_type(w.to_bytes(8, "little"))

    return unpack


def to_message(arbitration_id: int, data: bytes | bytearray) -> can.Message:
    """A python-can message for ``codec.encode(...)``: standard identifier; longer than 8
    bytes is a CAN FD frame with bit-rate switch (as the DBC declares those messages)."""
    import can  # only here: the codec itself does not depend on python-can

    n = len(data)
    if n > 8:
        return can.Message(arbitration_id=arbitration_id, is_extended_id=False, dlc=n, data=data, is_fd=True,
                           bitrate_switch=True)  # fmt: skip
    # Positional (timestamp, arbitration_id, is_extended_id, is_remote_frame, is_error_frame,
    # channel, dlc, data): a third cheaper than keywords, and this runs for every frame sent.
    return can.Message(0.0, arbitration_id, False, False, False, None, 8, data)
