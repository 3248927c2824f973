"""``abs-bench uds``: a workshop tester for the running ECU (UDS, ISO 14229, over ISO-TP).

    abs-bench uds --interface remote --channel 127.0.0.1:PORT read-dtc
    abs-bench uds read 0x0101 0x0110
    abs-bench uds clear-dtc
    abs-bench uds sessions

udsoncan's ``Client`` with its standard configuration and our DID codecs (``DID_CODECS``).
The ISO-TP transport is the kernel's (``can-isotp`` module, a CAN_ISOTP socket) on
socketcan where the kernel has it, else can-isotp's user-space stack over python-can (the
remote hub, python-can's virtual bus, socketcan without the module). The DIDs and DTCs
are the ECU's tables (``ecu.uds``).
"""

from __future__ import annotations

import argparse
import logging
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import isotp
import udsoncan
from udsoncan.client import Client
from udsoncan.connections import BaseConnection, IsoTPSocketConnection, PythonIsoTpConnection

import dbc
from dbc import kernel_isotp
from ecu import uds as server
from tools.errors import BenchError
from tools.rig.transport import choose


# udsoncan and can-isotp log every negative response and timeout; we report them in one line.
for _name in ("UdsClient", "Connection", "isotp"):
    logging.getLogger(_name).addHandler(logging.NullHandler())
    logging.getLogger(_name).propagate = False


class Scaled(udsoncan.DidCodec):
    """A big-endian integer times a resolution."""

    def __init__(self, fmt: str, scale: float = 1.0) -> None:
        self.fmt, self.scale = fmt, scale

    def encode(self, *values: Any) -> bytes:
        return struct.pack(self.fmt, round(values[0] / self.scale))

    def decode(self, payload: bytes) -> Any:
        raw = struct.unpack(self.fmt, payload)[0]
        return raw if self.scale == 1.0 else round(raw * self.scale, 6)

    def __len__(self) -> int:
        return struct.calcsize(self.fmt)


class Record(udsoncan.DidCodec):
    """A fixed record: named fields, each ``(name, struct format, resolution)``."""

    def __init__(self, *fields: tuple[str, str, float]) -> None:
        self.fields = fields
        self.fmt = ">" + "".join(f for _, f, _ in fields)

    def encode(self, *values: Any) -> bytes:
        raise NotImplementedError("read only")

    def decode(self, payload: bytes) -> Any:
        raw = struct.unpack(self.fmt, payload)
        return {n: (v if s == 1.0 else round(v * s, 6)) for (n, _, s), v in zip(self.fields, raw)}

    def __len__(self) -> int:
        return struct.calcsize(self.fmt)


class Schedule(udsoncan.DidCodec):
    """DID 0x0302: the slip-target steps, as ``[(from_s, slip), ...]``."""

    def encode(self, *values: Any) -> bytes:
        raise NotImplementedError("read only")

    def decode(self, payload: bytes) -> Any:
        return [(t / 1e3, round(s * 1e-4, 6)) for t, s in struct.iter_unpack(">Ih", payload[1 : 1 + 6 * payload[0]])]

    def __len__(self) -> int:
        raise udsoncan.DidCodec.ReadAllRemainingData


MODES = {int(m): m.name for m in dbc.EcuMode}
DID_CODECS: dict[int, udsoncan.DidCodec] = {
    0x0100: Scaled(">H", 0.01),
    0x0101: Scaled(">h", 1e-4),
    0x0102: Scaled(">h", 1e-4),
    0x0103: Scaled(">B"),
    0x0110: Record(("vehicle_speed_mps", "H", 0.01), ("slip", "h", 1e-4), ("slip_target", "h", 1e-4), ("mode", "B", 1.0)),
    0x0120: Record(("sliding_var", "h", 1e-4), ("gain_k", "f", 1.0), ("saturated", "B", 1.0)),
    0x0200: Scaled(">B"),
    0x0201: Record(("periods", "I", 1.0), ("timeouts", "H", 1.0), ("late_periods", "H", 1.0), ("error_frames", "H", 1.0),
                   ("rejected", "H", 1.0), *((r.lower(), "H", 1.0) for r in server.REASONS)),  # fmt: skip
    0x0300: Scaled(">H"),
    0x0301: Scaled(">B"),
    0x0302: Schedule(),
    0xF186: Scaled(">B"),
    0xF195: udsoncan.AsciiCodec(16),
}


def client_config() -> dict[str, Any]:
    """udsoncan's default client configuration plus our DID codecs."""
    cfg = dict(udsoncan.configs.default_client_config)
    cfg["data_identifiers"] = dict(DID_CODECS)
    return cfg


def _address() -> isotp.Address:
    return isotp.Address(isotp.AddressingMode.Normal_11bits, txid=dbc.frame_id(dbc.UdsRequest),
                         rxid=dbc.frame_id(dbc.UdsResponse))  # fmt: skip


@contextmanager
def connect(interface: str | None, channel: str | None, *, user_space: bool = False) -> Iterator[Client]:
    """An open udsoncan client to the ECU on the given bus (one-line BenchError otherwise)."""
    t = choose(interface, channel)
    if t.interface == "remote" and not t.channel:
        raise BenchError("interface remote: give the hub's --channel HOST:PORT (abs-bench run prints it in hub.txt)")
    bus = None
    conn: BaseConnection
    if t.interface == "socketcan" and not user_space and kernel_isotp():
        conn = IsoTPSocketConnection(t.channel, _address(), tpsock=None)
        conn.tpsock.set_opts(txpad=server.PADDING)  # 8-byte frames, as the DBC declares
    else:
        try:
            # only the ECU's responses: the tester has no use for the 3000 control frames a second
            bus = dbc.open_bus(t.interface, t.channel,
                               can_filters=dbc.bus.passing_only(dbc.frame_id(dbc.UdsResponse)))  # fmt: skip
        except dbc.BusOpenError as exc:
            raise BenchError(str(exc)) from None
        stack = isotp.CanStack(bus, address=_address(), params={"tx_padding": server.PADDING, "blocking_send": False})
        conn = PythonIsoTpConnection(stack)
    try:
        with Client(conn, config=client_config()) as client:
            yield client
    finally:
        if bus is not None:
            bus.shutdown()


def parse_did(text: str) -> int:
    try:
        did = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a data identifier is a number, e.g. 0x0101") from None
    if not 0 <= did <= 0xFFFF:
        raise argparse.ArgumentTypeError(f"{text!r}: a data identifier is 16 bits")
    return did


def _request(fn: Any, *args: Any) -> Any:
    """A client call; a negative response or a timeout as one line."""
    try:
        return fn(*args)
    except udsoncan.exceptions.NegativeResponseException as exc:
        r = exc.response
        raise BenchError(f"negative response 0x{r.code:02X} ({r.code_name}) to {r.service.get_name()}") from None
    except udsoncan.exceptions.TimeoutException as exc:
        raise BenchError(f"no answer from the ECU: {exc}") from None
    except udsoncan.exceptions.ConfigError as exc:
        raise BenchError(f"{exc}") from None


def dtc_lines(client: Client, mask: int) -> list[str]:
    """One line per DTC matching ``mask``: number, code, fault, status bits."""
    resp = _request(client.get_dtc_by_status_mask, mask)
    lines = []
    for d in resp.service_data.dtcs:
        st = d.status.get_byte_as_int()
        known = server.DTC_BY_NUMBER.get(d.id)
        name = f"{known.code} {known.fault}" if known else "(not ours)"
        lines.append(f"0x{d.id:06X} {name:<30} status 0x{st:02X} {' '.join(server.status_names(st))}")
    return lines


def _show(did: int, value: Any) -> str:
    name = server.DIDS[did].name if did in server.DIDS else "?"
    if did in (0x0103,):
        value = f"{value} ({MODES.get(value, '?')})"
    elif did == 0x0301:
        value = f"{value} ({server.FEEDBACK_KINDS[value]})" if value < len(server.FEEDBACK_KINDS) else value
    elif did == 0x0110:
        value = {**value, "mode": MODES.get(value["mode"], value["mode"])}
    return f"0x{did:04X} {value}    # {name}"


def run(args: argparse.Namespace) -> int:
    with connect(args.interface, args.channel, user_space=args.user_space) as client:
        if args.extended or args.action == "sessions":
            resp = _request(client.change_session, server.EXTENDED)
            if args.action == "sessions":
                print(f"extended session 0x03: P2 {resp.service_data.p2_server_max * 1e3:g} ms, "
                      f"P2* {resp.service_data.p2_star_server_max:g} s")  # fmt: skip
        if args.action == "read-dtc":
            n = _request(client.get_number_of_dtc_by_status_mask, args.mask).service_data.dtc_count
            print(f"{n} DTC(s) match status mask 0x{args.mask:02X}")
            for line in dtc_lines(client, args.mask):
                print(line)
        elif args.action == "clear-dtc":
            _request(client.clear_dtc, args.group)
            n = _request(client.get_number_of_dtc_by_status_mask, 0xFF).service_data.dtc_count
            print(f"cleared DTC group 0x{args.group:06X}; {n} DTC(s) now match status mask 0xFF")
        elif args.action == "read":
            for did in args.dids:
                value = _request(client.read_data_by_identifier, did).service_data.values[did]
                print(_show(did, value))
        elif args.action == "sessions":
            session = _request(client.read_data_by_identifier, 0xF186).service_data.values[0xF186]
            print(f"active session (0xF186): 0x{session:02X}")
            _request(client.tester_present)
            print("tester present: answered")
            resp = _request(client.change_session, server.DEFAULT)
            session = _request(client.read_data_by_identifier, 0xF186).service_data.values[0xF186]
            print(f"default session 0x01: P2 {resp.service_data.p2_server_max * 1e3:g} ms; active session 0x{session:02X}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("uds", help="read the running ECU's DTCs and data over UDS (ISO 14229 over ISO-TP)",
                       description="A UDS tester (udsoncan) for the running ECU: DTCs with their ISO 14229 status "
                                   "bits, data identifiers, sessions.")  # fmt: skip
    p.add_argument("--interface", help="socketcan, remote or virtual (default: vcan0 if present)")
    p.add_argument("--channel", help="vcan0, or the remote hub's HOST:PORT")
    p.add_argument("--user-space", action="store_true", help="can-isotp's user-space ISO-TP even where the kernel has it")
    p.add_argument("--extended", action="store_true", help="enter the extended session first (DID 0x0120)")
    acts = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    d = acts.add_parser("read-dtc", help="DTCs matching a status mask (reportDTCByStatusMask)")
    d.add_argument("--mask", type=lambda s: int(s, 0), default=0xFF, help="status mask (default 0xFF: all)")
    c = acts.add_parser("clear-dtc", help="ClearDiagnosticInformation")
    c.add_argument("--group", type=lambda s: int(s, 0), default=server.ALL_DTCS, help="DTC group (default 0xFFFFFF: all)")
    r = acts.add_parser("read", help="ReadDataByIdentifier: " + ", ".join(f"0x{d:04X}" for d in server.DIDS))
    r.add_argument("dids", nargs="+", type=parse_did, metavar="DID")
    acts.add_parser("sessions", help="DiagnosticSessionControl default and extended, TesterPresent")
    p.set_defaults(func=run)
