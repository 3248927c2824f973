"""AUTOSAR SecOC for the bus contract: truncated AES-128 CMAC and freshness, per data ID.

Secured frames (``BrakeCmd``, ``WheelSpeed``, ``VehicleSpeedRef``, ``BenchControl``) are
16-byte CAN FD frames: bytes 0-7 the payload (with its E2E profile 2 CRC and counter,
unchanged), bytes 8-11 the truncated freshness value, bytes 12-15 the truncated
authenticator. The layout is declared in the DBC (message attributes ``SecOC*`` and the
signals ``<Msg>_Freshness`` / ``<Msg>_MAC``) and checked here at load time
(:func:`secoc_layout`).

Authenticator: AES-128 CMAC (``cryptography``) over ``data ID (16 bit) | payload (8 bytes)
| freshness (64 bit)``, big-endian, its first 32 bits sent. That is exactly the data and
the packing of ``cantools.autosar.secoc.apply_authenticator`` (tests compare the two on
random frames), but cantools is not on the per-frame path: it packs with bitstruct
(about 10 us a frame) and reads SecOC properties from ARXML only, not from a DBC; so
:func:`cantools_message` attaches the DBC's properties to a cantools ``Message`` for
the reference, and :class:`Authenticator` packs with ``int.to_bytes`` and copies one
CMAC context made once per key (0.9 us a frame here against 3.6 us for a new one).

Freshness (``TIME_US``): cantools and AUTOSAR leave the freshness scheme to the
manufacturer. Ours is time based: a sender's freshness of a data ID is
``max(previous + 1, wall clock in us)``, so it is strictly increasing and close to the
time of sending; 32 of its 64 bits are sent. The receiver rebuilds the full value as the
one nearest its own wall clock with those low bits (+-35 min), checks the MAC over it,
and accepts the frame only if the value is newer than the last one it accepted for that
data ID and not older than ``MAX_AGE_S``. So a replayed frame is refused within a run
(not newer) and across runs or at a node's first frame (too old), which a counter
restarting at each run could not do. All nodes share one clock here (one host or one
QEMU guest); a vehicle would take it from a time master. A failed check leaves the
reference where it was: a forged frame can never push out the genuine ones.
"""

from __future__ import annotations

import enum
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Final

from cantools.database.can import Message
from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from .layout import LayoutError

KEY_BYTES: Final = 16  # AES-128
AUTH_ALGORITHM: Final = "AES-CMAC-128"
FRESHNESS_ALGORITHM: Final = "TIME_US"
MAX_AGE_S: Final = 1.0  # a frame whose freshness is older than this is stale (a replay, or hopelessly late)
_MAX_AGE_US: Final = int(MAX_AGE_S * 1e6)
_ATTRIBUTES: Final = ("SecOCAuthAlgorithm", "SecOCFreshnessAlgorithm", "SecOCDataId", "SecOCPayloadLength",
                      "SecOCFreshnessBits", "SecOCFreshnessTxBits", "SecOCAuthTxBits")  # fmt: skip


class KeyFileError(Exception):
    """A key file that cannot be used; the message is one line naming it."""


class SecOCStatus(enum.Enum):
    """The receiver's verdict on one secured frame."""

    OK = 0
    BAD_MAC = 1  # the authenticator does not verify: forged, or corrupted past the CRC
    STALE = 2  # authentic, but its freshness is not newer than the last accepted or too old: a replay


def wall_clock_us() -> int:
    """The freshness clock: wall-clock time in microseconds (shared by every node of a host)."""
    return time.time_ns() // 1000


class SecOCLayout:
    """One secured message's SecOC layout, as the DBC declares it."""

    __slots__ = ("data_id", "payload_length", "freshness_bits", "freshness_tx_bits", "auth_tx_bits", "length")

    def __init__(self, data_id: int, payload_length: int, freshness_bits: int, freshness_tx_bits: int,
                 auth_tx_bits: int) -> None:  # fmt: skip
        self.data_id, self.payload_length = data_id, payload_length
        self.freshness_bits, self.freshness_tx_bits, self.auth_tx_bits = freshness_bits, freshness_tx_bits, auth_tx_bits
        self.length = payload_length + (freshness_tx_bits + auth_tx_bits) // 8


def _attr(message: Message, name: str) -> object:
    from .database import _attribute

    return _attribute(message, name)


def secoc_layout(message: Message) -> SecOCLayout | None:
    """The message's SecOC layout from its DBC attributes, or None if it is not secured.

    Checked against what this implementation does (AES-128 CMAC, TIME_US freshness of 64
    bits, an 8-byte payload, byte-aligned truncations filling the frame) and against the
    ``<Msg>_Freshness`` and ``<Msg>_MAC`` signals, MSB first right after the payload.
    """
    algorithm = _attr(message, "SecOCAuthAlgorithm")
    if not algorithm:
        return None
    name = message.name
    values = {a: _attr(message, a) for a in _ATTRIBUTES}
    if algorithm != AUTH_ALGORITHM or values["SecOCFreshnessAlgorithm"] != FRESHNESS_ALGORITHM:
        raise LayoutError(f"{name}: SecOC must be {AUTH_ALGORITHM} with {FRESHNESS_ALGORITHM} freshness")
    layout = SecOCLayout(*(int(values[a]) for a in _ATTRIBUTES[2:]))  # type: ignore[call-overload]
    if layout.payload_length != 8 or layout.freshness_bits != 64:
        raise LayoutError(f"{name}: SecOC needs an 8-byte payload and 64-bit freshness")
    if layout.freshness_tx_bits % 8 or layout.auth_tx_bits % 8 or not 0 < layout.freshness_tx_bits <= 64 \
            or not 0 < layout.auth_tx_bits <= 128:  # fmt: skip
        raise LayoutError(f"{name}: SecOC truncations must be whole bytes")
    if layout.length != message.length:
        raise LayoutError(f"{name}: SecOC layout needs {layout.length} bytes, the DBC says {message.length}")
    signals = {s.name: s for s in message.signals}
    for signal, start_byte, bits in ((f"{name}_Freshness", 8, layout.freshness_tx_bits),
                                     (f"{name}_MAC", 8 + layout.freshness_tx_bits // 8, layout.auth_tx_bits)):  # fmt: skip
        s = signals.get(signal)
        if s is None or s.byte_order != "big_endian" or s.start != start_byte * 8 + 7 or s.length != bits:
            raise LayoutError(f"{name}: SecOC needs {signal} MSB first at byte {start_byte}, {bits} bits")
    return layout


def secoc_signals(message: Message) -> frozenset[str]:
    """The signal names SecOC owns in a secured message (the codec does not pack them)."""
    return frozenset({f"{message.name}_Freshness", f"{message.name}_MAC"})


def cantools_message(message: Message) -> Message:
    """A copy of ``message`` carrying its SecOC properties the way cantools reads them from
    ARXML, for ``cantools.autosar.secoc`` (the reference the tests compare with)."""
    import copy

    from cantools.database.can.formats.arxml.message_specifics import AutosarMessageSpecifics
    from cantools.database.can.formats.arxml.secoc_properties import AutosarSecOCProperties

    layout = secoc_layout(message)
    if layout is None:
        raise ValueError(f"{message.name} is not secured")
    msg = copy.copy(message)
    spec = AutosarMessageSpecifics()
    spec._secoc = AutosarSecOCProperties(auth_algorithm_name=AUTH_ALGORITHM, freshness_algorithm_name=FRESHNESS_ALGORITHM,
                                         payload_length=layout.payload_length, data_id=layout.data_id,
                                         auth_tx_bit_length=layout.auth_tx_bits,
                                         freshness_bit_length=layout.freshness_bits,
                                         freshness_tx_bit_length=layout.freshness_tx_bits)  # fmt: skip
    msg.autosar = spec
    return msg


# -- keys -------------------------------------------------------------------------------------


def keygen(path: Path) -> None:
    """Write a new random AES-128 key to ``path`` (hex, mode 0600); refuses to overwrite."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f"key file {path}: exists already (remove it first to make a new key)") from None
    except OSError as exc:
        raise KeyFileError(f"key file {path}: {exc.strerror}") from None
    with os.fdopen(fd, "w") as fh:
        fh.write(os.urandom(KEY_BYTES).hex() + "\n")


def load_key(path: Path) -> bytes:
    """The key in ``path`` (as :func:`keygen` writes it)."""
    try:
        text = Path(path).read_text().strip()
    except OSError as exc:
        raise KeyFileError(f"key file {path}: {exc.strerror or exc}") from None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"key file {path}: not a {KEY_BYTES * 8}-bit key in hex (make one with 'abs-bench keygen')")
    return key


# -- authenticator and freshness ---------------------------------------------------------------


class Authenticator:
    """Truncated AES-128 CMAC of one data ID; the CMAC context is made once per key and copied."""

    __slots__ = ("_base", "_prefix", "_n")

    def __init__(self, key: bytes, layout: SecOCLayout) -> None:
        self._base = CMAC(algorithms.AES(key))
        self._prefix = layout.data_id.to_bytes(2, "big")
        self._n = layout.auth_tx_bits // 8

    def mac(self, payload: bytes | bytearray, freshness: int) -> bytes:
        """The truncated authenticator over data ID, ``payload`` (8 bytes) and the full freshness."""
        c = self._base.copy()
        c.update(self._prefix + bytes(payload[:8]) + freshness.to_bytes(8, "big"))
        return c.finalize()[: self._n]

    def full_mac(self, data: bytes) -> bytes:
        """The whole 16-byte CMAC of ``data`` (cantools' ``authenticator_fn`` in the tests)."""
        c = self._base.copy()
        c.update(data)
        return c.finalize()


class SecOCTx:
    """Sender side of one data ID: freshness = max(last + 1, clock), payload + FV + MAC."""

    __slots__ = ("auth", "freshness", "_mask", "_fv_bytes")

    def __init__(self, key: bytes, layout: SecOCLayout) -> None:
        self.auth = Authenticator(key, layout)
        self.freshness = 0
        self._mask = (1 << layout.freshness_tx_bits) - 1
        self._fv_bytes = layout.freshness_tx_bits // 8

    def protect(self, payload: bytes | bytearray, now_us: int) -> bytes:
        """The secured frame of an 8-byte ``payload`` sent at ``now_us``."""
        fv = self.freshness + 1
        if now_us > fv:
            fv = now_us
        self.freshness = fv
        head = bytes(payload[:8])
        return head + (fv & self._mask).to_bytes(self._fv_bytes, "big") + self.auth.mac(head, fv)


_OK: Final = SecOCStatus.OK
_BAD_MAC: Final = SecOCStatus.BAD_MAC
_STALE: Final = SecOCStatus.STALE


class SecOCRx:
    """Receiver side of one data ID: its own freshness reference (the last accepted value)."""

    __slots__ = ("auth", "reference", "_bits", "_mask", "_half", "_fv_end", "_mac_end")

    def __init__(self, key: bytes, layout: SecOCLayout) -> None:
        self.auth = Authenticator(key, layout)
        self.reference: int | None = None
        self._bits = layout.freshness_tx_bits
        self._mask = (1 << self._bits) - 1
        self._half = 1 << (self._bits - 1)
        self._fv_end = 8 + self._bits // 8
        self._mac_end = self._fv_end + layout.auth_tx_bits // 8

    def freshness_of(self, data: bytes | bytearray, now_us: int) -> int:
        """The full freshness value of a frame: the one nearest ``now_us`` with its low bits."""
        tx = int.from_bytes(data[8 : self._fv_end], "big")
        fv = (now_us & ~self._mask) | tx
        if fv - now_us > self._half:
            fv -= self._mask + 1
        elif now_us - fv > self._half:
            fv += self._mask + 1
        return fv

    def check(self, data: bytes | bytearray, now_us: int) -> SecOCStatus:
        """Verify one secured frame received at ``now_us``; the reference moves only on OK."""
        fv = self.freshness_of(data, now_us)
        if self.auth.mac(data, fv) != data[self._fv_end : self._mac_end]:
            return _BAD_MAC
        ref = self.reference
        if (ref is not None and fv <= ref) or fv < now_us - _MAX_AGE_US or fv > now_us + _MAX_AGE_US:
            return _STALE
        self.reference = fv
        return _OK


def _unread() -> int | None:
    return None


def freshness_clock(secoc: SecOC | None) -> Callable[[], int | None]:
    """What a node's driver reads for the node (which reads no clock) as the SecOC freshness
    time: the wall clock in us, or, without SecOC, nothing (no clock read per frame)."""
    return wall_clock_us if secoc is not None else _unread


class SecOC:
    """A node's SecOC: the shared key and the freshness clock (injected, so tests can set it).

    ``tx(layout)`` / ``rx(layout)`` make the per-data-ID sender and receiver.
    """

    __slots__ = ("key", "clock_us")

    def __init__(self, key: bytes, clock_us: Callable[[], int] = wall_clock_us) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"SecOC needs a {KEY_BYTES}-byte key")
        self.key, self.clock_us = key, clock_us

    @classmethod
    def from_file(cls, path: Path, clock_us: Callable[[], int] = wall_clock_us) -> SecOC:
        return cls(load_key(path), clock_us)

    def tx(self, layout: SecOCLayout) -> SecOCTx:
        return SecOCTx(self.key, layout)

    def rx(self, layout: SecOCLayout) -> SecOCRx:
        return SecOCRx(self.key, layout)
