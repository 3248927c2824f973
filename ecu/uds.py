"""The ECU's UDS server (ISO 14229-1) over ISO-TP (ISO 15765-2): a tester reads the ECU live.

udsoncan is a client library and no well-kept Python UDS *server* exists, so the server
is ours, kept small and table-driven: ``SERVICES`` (service ID -> handler, the sessions it
runs in), ``DIDS`` (data identifier -> its bytes, the sessions it is readable in) and
``ecu.dtcs.DTCS`` (fault kind of ``ecu.diagnostics.FaultMemory`` -> DTC number).
``UdsServer.handle`` is pure bookkeeping: one request in, one response (or none) out, on
the ECU's state as its diagnostic board shows it (``ecu.diag_board.DiagView``, read once
per request); it reads nothing of the ECU node itself, so it runs apart from the control
loop, in the diagnostic task (``ecu.diag_task``), and a tester can never delay a period.

``UdsLink`` puts the server behind can-isotp's ``TransportLayerLogic`` (the transport
without threads or sockets: its rxfn a queue of received frames, its txfn a list of frames
to send; its timers N_Bs and N_Cr read its own clock), for the buses without the kernel's
ISO-TP (the remote hub, python-can's virtual bus); on SocketCAN with the can-isotp module
the kernel does the transport (``ecu.diag_task``).

Negative responses follow ISO 14229-1's order of checks: service (0x11), service in the
active session (0x7F), length (0x13), sub-function (0x12), identifier or DTC group in range
and in the session (0x31), conditions (0x22), response length (0x14).

DTC status bits (ISO 14229-1 D.2), derived from the fault memory at each read. The ECU's
tests run every period, one operation cycle lasts from ECU start to stop, and a fault is
confirmed at its first report (the ECU writes its fault memory at once):

* bit 0 testFailed: the fault holds now (its fallback is on) or was reported in the last period;
* bit 1 testFailedThisOperationCycle, bit 2 pendingDTC, bit 3 confirmedDTC and bit 5
  testFailedSinceLastClear: reported since the last ClearDiagnosticInformation;
* bit 4 testNotCompletedSinceLastClear and bit 6 testNotCompletedThisOperationCycle: no
  period handled since the clear (or start);
* bit 7 warningIndicatorRequested: the fault holds the ECU in fallback (ABS warning lamp on).

``ClearDiagnosticInformation`` clears the tester's view (counts from the clear on); the
run's own record of every fault (``summary.json``) keeps them all.
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import isotp

import dbc
from dbc import CanFrame

from .diag_board import DiagView
from .dtcs import DTC_BY_NUMBER, DTC_FAULTS, DTCS, REASONS, Dtc

if TYPE_CHECKING:
    from .config import EcuConfig

__all__ = ["DTCS", "DTC_BY_NUMBER", "DTC_FAULTS", "REASONS", "Dtc", "UdsServer", "UdsLink", "DIDS", "SERVICES"]

DEFAULT: Final = 0x01  # DiagnosticSessionControl sub-functions: the sessions
EXTENDED: Final = 0x03
ALL_SESSIONS: Final = frozenset({DEFAULT, EXTENDED})
P2_MS: Final = 50  # the server answers within 50 ms (P2), or 5 s after a pending response (P2*)
P2_STAR_MS: Final = 5000
S3_S: Final = 5.0  # a non-default session ends 5 s after the last request (S3 server)
MAX_RESPONSE: Final = 4095  # an ISO-TP message on classic CAN
PADDING: Final = 0xCC  # every frame the ECU sends is 8 bytes, as the DBC declares
SUPPRESS: Final = 0x80  # suppressPosRspMsgIndicationBit of a sub-function

# Negative response codes (ISO 14229-1 A.1)
SERVICE_NOT_SUPPORTED: Final = 0x11
SUB_FUNCTION_NOT_SUPPORTED: Final = 0x12
INCORRECT_LENGTH: Final = 0x13
RESPONSE_TOO_LONG: Final = 0x14
CONDITIONS_NOT_CORRECT: Final = 0x22
REQUEST_OUT_OF_RANGE: Final = 0x31
SERVICE_NOT_IN_SESSION: Final = 0x7F

# DTC status bits (ISO 14229-1 D.2)
TEST_FAILED: Final = 0x01
TEST_FAILED_THIS_CYCLE: Final = 0x02
PENDING: Final = 0x04
CONFIRMED: Final = 0x08
NOT_COMPLETED_SINCE_CLEAR: Final = 0x10
FAILED_SINCE_CLEAR: Final = 0x20
NOT_COMPLETED_THIS_CYCLE: Final = 0x40
WARNING_INDICATOR: Final = 0x80
AVAILABILITY_MASK: Final = 0xFF  # the ECU reports every bit
STATUS_BITS: Final = ("testFailed", "testFailedThisOperationCycle", "pendingDTC", "confirmedDTC",
                      "testNotCompletedSinceLastClear", "testFailedSinceLastClear",
                      "testNotCompletedThisOperationCycle", "warningIndicatorRequested")  # fmt: skip
DTC_FORMAT_ISO14229: Final = 0x01  # DTCFormatIdentifier of reportNumberOfDTCByStatusMask
ALL_DTCS: Final = 0xFFFFFF


class Nrc(Exception):
    """A negative response with its code."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


def status_names(status: int) -> list[str]:
    """The ISO 14229 names of the bits set in a DTC status byte."""
    return [name for i, name in enumerate(STATUS_BITS) if status >> i & 1]


def _i16(x: float, scale: float) -> bytes:
    return struct.pack(">h", max(-32768, min(32767, round(x / scale))))


def _u16(x: float, scale: float = 1.0) -> bytes:
    return struct.pack(">H", max(0, min(0xFFFF, round(x / scale))))


FEEDBACK_KINDS: Final = ("state", "ekf", "sliding")  # DID 0x0301's values (ecu.config.FEEDBACKS)


@dataclass(frozen=True)
class Did:
    """A data identifier: its name, what it reads of the ECU, where it can be read."""

    name: str
    read: Callable[["UdsServer"], bytes]
    sessions: frozenset[int] = ALL_SESSIONS


def _live(srv: UdsServer) -> tuple[float, float, float, int]:
    v = srv.view
    if not v.has_output:
        raise Nrc(CONDITIONS_NOT_CORRECT)  # no period computed yet
    return v.speed_mps, v.slip, v.slip_target, v.mode


def _live_record(srv: UdsServer) -> bytes:
    v, slip, target, mode = _live(srv)
    return _u16(v, 0.01) + _i16(slip, 1e-4) + _i16(target, 1e-4) + bytes([mode])


def _internals(srv: UdsServer) -> bytes:
    v = srv.view
    if not v.has_output:
        raise Nrc(CONDITIONS_NOT_CORRECT)
    return _i16(v.sliding_var, 1e-4) + struct.pack(">f", v.gain_k) + bytes([int(v.saturated)])


def _counters(srv: UdsServer) -> bytes:
    v = srv.view
    per_reason = b"".join(_u16(v.rejections[r]) for r in REASONS)
    return (struct.pack(">I", v.handled & 0xFFFFFFFF) + _u16(v.timeouts) + _u16(v.late_periods)
            + _u16(v.error_frames) + _u16(v.rejected_total) + per_reason)  # fmt: skip


def _schedule(srv: UdsServer) -> bytes:
    steps = srv.cfg.core.p.target.steps
    return bytes([len(steps)]) + b"".join(struct.pack(">I", round(t * 1e3)) + _i16(s, 1e-4) for t, s in steps)


def _version(srv: UdsServer) -> bytes:
    return SOFTWARE_VERSION.encode("ascii")[:16].ljust(16)


def _software_version() -> str:
    try:
        from importlib.metadata import version

        return f"abs-bench {version('abs-bench')}"
    except Exception:  # not installed (a source tree on PYTHONPATH)
        return "abs-bench"


SOFTWARE_VERSION: Final = _software_version()

# Data identifiers: live values (0x01xx), faults (0x02xx), calibration (0x03xx), ISO's
# identification (0xF1xx). Big-endian; slips in 1e-4, speeds in 0.01 m/s. README, "Diagnostics (UDS)".
DIDS: Final[dict[int, Did]] = {
    0x0100: Did("vehicle-speed estimate [0.01 m/s, u16]", lambda s: _u16(_live(s)[0], 0.01)),
    0x0101: Did("slip estimate [1e-4, s16]", lambda s: _i16(_live(s)[1], 1e-4)),
    0x0102: Did("slip target [1e-4, s16]", lambda s: _i16(_live(s)[2], 1e-4)),
    0x0103: Did("ECU mode [u8: 0 PASSIVE, 1 ABS_ACTIVE, 2 FALLBACK]", lambda s: bytes([_live(s)[3]])),
    0x0110: Did("live record: 0x0100, 0x0101, 0x0102, 0x0103", _live_record),
    0x0120: Did("controller internals: sliding variable s [1e-4, s16], gain k [f32], saturated [u8]",
                _internals, frozenset({EXTENDED})),  # fmt: skip
    0x0200: Did("fault flags [u8, EcuStatus.FaultFlags bits]", lambda s: bytes([s.view.fault_flags])),
    0x0201: Did("fault counters: periods [u32]; timeouts, late periods, error frames, rejected, "
                "rejected per reason (" + ", ".join(REASONS) + ") [u16 each]", _counters),  # fmt: skip
    0x0300: Did("control period [us, u16]", lambda s: _u16(s.cfg.period_s, 1e-6)),
    0x0301: Did("controller feedback [u8: 0 state, 1 ekf, 2 sliding]",
                lambda s: bytes([FEEDBACK_KINDS.index(s.cfg.feedback)])),  # fmt: skip
    0x0302: Did("slip-target schedule: steps [u8], then per step from [ms, u32] and slip [1e-4, s16]", _schedule),
    0xF186: Did("active diagnostic session [u8]", lambda s: bytes([s.session])),
    0xF195: Did("software version [ASCII, 16]", _version),
}


@dataclass(frozen=True)
class Service:
    name: str
    handle: Callable[["UdsServer", bytes], bytes | None]
    min_length: int
    sessions: frozenset[int] = ALL_SESSIONS


def _sub(req: bytes, length: int, supported: tuple[int, ...]) -> tuple[int, bool]:
    """A request's sub-function (without the suppress bit) and whether to suppress the response."""
    sub = req[1] & ~SUPPRESS
    if sub not in supported:
        raise Nrc(SUB_FUNCTION_NOT_SUPPORTED)
    if len(req) != length:
        raise Nrc(INCORRECT_LENGTH)
    return sub, bool(req[1] & SUPPRESS)


def _session_control(srv: UdsServer, req: bytes) -> bytes | None:
    sub, quiet = _sub(req, 2, (DEFAULT, EXTENDED))
    srv.enter_session(sub)
    return None if quiet else bytes([0x50, sub]) + struct.pack(">HH", P2_MS, P2_STAR_MS // 10)


def _tester_present(srv: UdsServer, req: bytes) -> bytes | None:
    _, quiet = _sub(req, 2, (0x00,))
    return None if quiet else b"\x7e\x00"


def _read_data(srv: UdsServer, req: bytes) -> bytes:
    if (len(req) - 1) % 2:
        raise Nrc(INCORRECT_LENGTH)
    out = bytearray(b"\x62")
    for i in range(1, len(req), 2):
        did = req[i] << 8 | req[i + 1]
        spec = DIDS.get(did)
        if spec is None or srv.session not in spec.sessions:
            raise Nrc(REQUEST_OUT_OF_RANGE)  # unknown, or not readable in this session
        out += req[i : i + 2] + spec.read(srv)
    return bytes(out)


def _read_dtc(srv: UdsServer, req: bytes) -> bytes:
    sub = req[1] & ~SUPPRESS
    if sub not in (0x01, 0x02, 0x0A):
        raise Nrc(SUB_FUNCTION_NOT_SUPPORTED)
    if len(req) != (2 if sub == 0x0A else 3):
        raise Nrc(INCORRECT_LENGTH)
    mask = req[2] if sub != 0x0A else 0xFF
    statuses = srv.dtc_statuses()
    if sub == 0x01:  # reportNumberOfDTCByStatusMask
        n = sum(1 for st in statuses.values() if st & mask)
        return bytes([0x59, 0x01, AVAILABILITY_MASK, DTC_FORMAT_ISO14229]) + struct.pack(">H", n)
    out = bytearray([0x59, sub, AVAILABILITY_MASK])
    for d in DTCS:  # reportDTCByStatusMask, reportSupportedDTC (every DTC, mask 0xFF... or 0)
        st = statuses[d.number]
        if st & mask or sub == 0x0A:
            out += d.number.to_bytes(3, "big") + bytes([st])
    return bytes(out)


def _clear_dtc(srv: UdsServer, req: bytes) -> bytes:
    if len(req) != 4:
        raise Nrc(INCORRECT_LENGTH)
    group = int.from_bytes(req[1:4], "big")
    if group != ALL_DTCS and group not in DTC_BY_NUMBER:
        raise Nrc(REQUEST_OUT_OF_RANGE)
    srv.clear(None if group == ALL_DTCS else DTC_BY_NUMBER[group].fault)
    return b"\x54"


def _control_dtc_setting(srv: UdsServer, req: bytes) -> bytes | None:
    sub = req[1] & ~SUPPRESS
    if sub not in (0x01, 0x02):
        raise Nrc(SUB_FUNCTION_NOT_SUPPORTED)
    srv.dtc_setting(sub == 0x01)  # DTCSettingControlOptionRecord (any further bytes) is not used
    return None if req[1] & SUPPRESS else bytes([0xC5, sub])


SERVICES: Final[dict[int, Service]] = {
    0x10: Service("DiagnosticSessionControl", _session_control, 2),
    0x3E: Service("TesterPresent", _tester_present, 2),
    0x22: Service("ReadDataByIdentifier", _read_data, 3),
    0x19: Service("ReadDTCInformation", _read_dtc, 2),
    0x14: Service("ClearDiagnosticInformation", _clear_dtc, 4),
    0x85: Service("ControlDTCSetting", _control_dtc_setting, 2, frozenset({EXTENDED})),
}


class UdsServer:
    """The ECU's UDS server: ``handle(request, now_s)`` -> the response, or None. ``cfg`` is
    the ECU's calibration; ``board`` gives the ECU's state at each request."""

    cfg: EcuConfig
    session: int
    view: DiagView

    def __init__(self, cfg: EcuConfig, board: Callable[[], DiagView]) -> None:
        self.cfg = cfg
        self.board = board
        self.view = board()
        self.session = DEFAULT
        self.requests = 0  # requests handled
        self._last_request_s = 0.0
        self._cleared: dict[str, int] = {}  # the fault memory's counts at the last clear
        self._handled_at_clear = 0
        self._frozen: dict[str, tuple[int, float]] | None = None  # ControlDTCSetting off: the records then
        self._frozen_t = 0.0

    def handle(self, req: bytes, now_s: float) -> bytes | None:
        """One request; the positive or negative response (None: suppressed, or empty request)."""
        if not req:
            return None
        if self.session != DEFAULT and now_s - self._last_request_s > S3_S:
            self.enter_session(DEFAULT)  # no request within S3: back to the default session
        self._last_request_s = now_s
        self.requests += 1
        self.view = self.board()  # one snapshot for the whole request
        sid = req[0]
        service = SERVICES.get(sid)
        try:
            if service is None:
                raise Nrc(SERVICE_NOT_SUPPORTED)
            if self.session not in service.sessions:
                raise Nrc(SERVICE_NOT_IN_SESSION)
            if len(req) < service.min_length:
                raise Nrc(INCORRECT_LENGTH)
            resp = service.handle(self, req)
            if resp is not None and len(resp) > MAX_RESPONSE:
                raise Nrc(RESPONSE_TOO_LONG)
            return resp
        except Nrc as nrc:
            return bytes([0x7F, sid, nrc.code])

    def enter_session(self, session: int) -> None:
        self.session = session
        if session == DEFAULT:
            self._frozen = None  # DTC setting is on again in the default session

    def dtc_setting(self, on: bool) -> None:
        """ControlDTCSetting: off freezes the DTC statuses as they are."""
        if on:
            self._frozen = None
        elif self._frozen is None:
            self._frozen = dict(self.view.records)
            self._frozen_t = self.view.period_time_s

    def clear(self, fault: str | None) -> None:
        """ClearDiagnosticInformation of one fault kind (or all): counts start again from now."""
        for name, (count, _) in self.view.records.items():
            if fault is None or name == fault:
                self._cleared[name] = count
        if self._frozen is not None:
            self._frozen = {k: v for k, v in self._frozen.items() if fault is not None and k != fault}
        if fault is None:
            self._handled_at_clear = self.view.handled

    def dtc_statuses(self) -> dict[int, int]:
        """The status byte of every DTC, by number (see the module doc)."""
        v = self.view
        if self._frozen is not None:
            records, t = self._frozen, self._frozen_t
        else:
            records, t = v.records, v.period_time_s
        completed = v.handled > self._handled_at_clear
        not_done = 0 if completed else NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE
        out: dict[int, int] = {}
        for d in DTCS:
            count, last_s = records.get(d.fault, (0, 0.0))
            st = not_done
            if count > self._cleared.get(d.fault, 0):
                st |= TEST_FAILED_THIS_CYCLE | PENDING | CONFIRMED | FAILED_SINCE_CLEAR
                holds = d.flag is not None and v.fallback and bool(v.fault_flags & d.flag)
                if holds:
                    st |= TEST_FAILED | WARNING_INDICATOR
                elif last_s >= t - 0.5 * self.cfg.period_s:
                    st |= TEST_FAILED  # reported in the last period
            out[d.number] = st
        return out


class UdsLink:
    """The server behind can-isotp's transport, sans I/O: ``feed`` received frames,
    ``service`` returns the frames to send."""

    def __init__(self, server: UdsServer) -> None:
        self.server = server
        self.rx_id, self.tx_id = dbc.frame_id(dbc.UdsRequest), dbc.frame_id(dbc.UdsResponse)
        self._inbox: deque[isotp.CanMessage] = deque()
        self._outbox: list[CanFrame] = []
        address = isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=self.rx_id, txid=self.tx_id)
        # blocksize 0, STmin 0: a tester may send a long request in one go
        self.stack = isotp.TransportLayerLogic(self._rx, self._tx, address, error_handler=self._error,
                                               params={"tx_padding": PADDING, "blocksize": 0, "stmin": 0})  # fmt: skip
        self.errors = 0
        self._active = False  # frames fed or a transfer under way: what ``busy`` reads, per frame

    def _rx(self, timeout: float) -> isotp.CanMessage | None:
        return self._inbox.popleft() if self._inbox else None

    def _tx(self, msg: isotp.CanMessage) -> None:
        self._outbox.append(CanFrame(msg.arbitration_id, bytes(msg.data)))

    def _error(self, exc: Exception) -> None:
        self.errors += 1  # a broken transfer (timeouts, unexpected frames): the tester retries

    def feed(self, arbitration_id: int, pdu: bytes) -> None:
        """One received ISO-TP frame (cheap: the work is done in ``service``)."""
        self._inbox.append(isotp.CanMessage(arbitration_id, len(pdu), pdu))
        self._active = True

    @property
    def busy(self) -> bool:
        """Frames to take in, a request being received or a response being sent. Read by the
        diagnostic task at every wake-up, so it is a flag that ``feed`` sets and ``service``
        updates, not four calls into can-isotp (about 60 us inside the TCG guest)."""
        return self._active

    def service(self, now_s: float) -> list[CanFrame]:
        """Run the transport and the server once (bounded: the frames received so far and
        one flow-control block of the response); the frames to send."""
        stack = self.stack
        stack.process()
        while (req := stack.recv()) is not None:
            resp = self.server.handle(bytes(req), now_s)
            if resp is not None:
                stack.send(resp)
                stack.process()
        out, self._outbox = self._outbox, []
        self._active = bool(self._inbox) or stack.transmitting() or stack.rx_state is not stack.RxState.IDLE \
            or stack.available()
        return out
