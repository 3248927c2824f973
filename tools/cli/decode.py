"""``abs-bench decode``: print every frame of a capture decoded, or check the capture.

    abs-bench decode out/run/capture.log                 # one line per frame
    abs-bench decode out/run/capture.log --check         # the contract check only
    abs-bench decode out/run/capture.blf --check --json  # the check as JSON

Lines look like ``cantools decode --single-line``'s: ``timestamp Name(Sig: value unit, ...)``,
signals in DBC order, value-table names for enums. Frames the codec rejects are printed
with the reason and their raw payload. The exit status is 1 when the check fails (bad
CRC, unanswered WheelSpeed, non-contiguous seq; see ``tools.analysis.capture_log``), in both
modes; without ``--check`` one line on stderr then says why.
"""

from __future__ import annotations

import argparse
import enum
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from dbc import Codec, Rejected

from tools.analysis.capture_log import Capture, check_capture, format_id, format_report, load_codec, read_capture


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("decode", help="print a capture's frames decoded, or check it (--check)",
                       description="Decode a capture (.log, .asc, .blf) with the bus contract; with --check "
                                   "print only the contract check. Exit status 1 when the check fails.")  # fmt: skip
    p.add_argument("log", type=Path, metavar="LOG", help="capture file (.log, .asc or .blf)")
    p.add_argument("--strict", action="store_true",
                   help="refuse a .log with an unparsable line (default: skip it and report its number)")
    p.add_argument("--dbc", type=Path, help="DBC to decode with (default: the packaged abs_bench.dbc)")
    p.add_argument("--check", action="store_true", help="print only the check report")
    p.add_argument("--json", action="store_true",
                   help="JSON: the report with --check, else one JSON object per frame (JSON Lines)")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cap = read_capture(args.log, load_codec(args.dbc), strict=args.strict)
    report_skipped(cap, "decode")
    report = check_capture(cap)
    try:
        if args.check:
            print(json.dumps(report.to_dict(), indent=2) if args.json else format_report(report))
        else:
            lines = json_lines(cap) if args.json else text_lines(cap)
            write_lines(lines)
            if not report.ok:
                print(f"abs-bench decode: check failed: {report.failures[0]}"
                      f"{f' (+{len(report.failures) - 1} more)' if len(report.failures) > 1 else ''}; "
                      "see --check", file=sys.stderr)  # fmt: skip
    except BrokenPipeError:  # `abs-bench decode cap.log | head`: the reader has gone
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0 if report.ok else 1


def report_skipped(cap: Capture, command: str) -> None:
    """One line on stderr per unparsable line that was skipped, with its number."""
    for n, why in cap.skipped:
        print(f"abs-bench {command}: {cap.path}:{n}: skipped an unparsable line ({why})", file=sys.stderr)


def write_lines(lines: Iterator[str], chunk: int = 4096) -> None:
    """Write lines in chunks: one write per line would cost more than the decoding."""
    buf: list[str] = []
    for line in lines:
        buf.append(line)
        if len(buf) >= chunk:
            sys.stdout.write("\n".join(buf) + "\n")
            buf.clear()
    if buf:
        sys.stdout.write("\n".join(buf) + "\n")
    sys.stdout.flush()


# --- formatting ---------------------------------------------------------------------------


class _Layout:
    """Per message: its signals in DBC order, each with how to show its value."""

    def __init__(self, codec: Codec) -> None:
        self.by_type: dict[type, tuple[str, list[tuple[str, int | None, str, int]]]] = {}
        for spec in codec.specs:
            pos = {f.signal.name: i for i, f in enumerate(spec.fields)}
            cols = []
            for sig in spec.message.signals:
                if sig.name.endswith(("_Freshness", "_MAC")):
                    continue  # SecOC's trailer: checked by the receivers, not a value to read
                # None: not a frame field, i.e. the E2E CRC, taken from the payload byte
                cols.append((sig.name, pos.get(sig.name), sig.unit or "", _decimals(sig.scale)))
            self.by_type[spec.frame_type] = (spec.name, cols)


def _decimals(scale: float) -> int:
    """Decimal places that show every value of a signal with this factor exactly."""
    for d in range(10):
        if abs(scale * 10**d - round(scale * 10**d)) < 1e-9:
            return d
    return 10


def _value(v: Any, decimals: int) -> Any:
    if isinstance(v, enum.IntFlag):
        return "|".join(m.name for m in type(v) if m.value and m in v) or 0  # type: ignore[union-attr]
    if isinstance(v, enum.IntEnum):
        return v.name
    if isinstance(v, float):
        return round(v, decimals)
    return v


def _signals(frame: Any, cols: list[tuple[str, int | None, str, int]], crc: int) -> Iterator[tuple[str, Any, str]]:
    for name, pos, unit, decimals in cols:
        yield name, (crc if pos is None else _value(frame[pos], decimals)), unit


def text_lines(cap: Capture) -> Iterator[str]:
    """One line per frame: ``timestamp Name(Sig: value unit, ...)``."""
    layout = _Layout(cap.codec)
    for i, d in enumerate(cap.decoded):
        t = f"{cap.t_s[i]:.6f}"
        if isinstance(d, Rejected):
            raw = cap.data[i, : cap.dlc[i]].tobytes().hex().upper()
            what = f"{d.message}: " if d.message else ""
            yield f"{t} {format_id(int(cap.arbitration_id[i]), bool(cap.is_extended[i]))} {what}rejected, {d.reason.value} [{raw}]"
            continue
        name, cols = layout.by_type[type(d)]
        body = ", ".join(f"{n}: {v}{' ' + u if u else ''}" for n, v, u in _signals(d, cols, int(cap.data[i, 0])))
        yield f"{t} {name}({body})"


def json_lines(cap: Capture) -> Iterator[str]:
    """One JSON object per frame (JSON Lines); values as in :func:`text_lines`, no units."""
    layout = _Layout(cap.codec)
    for i, d in enumerate(cap.decoded):
        rec: dict[str, Any] = {"t": float(cap.t_s[i]),
                               "id": format_id(int(cap.arbitration_id[i]), bool(cap.is_extended[i]))}  # fmt: skip
        if isinstance(d, Rejected):
            rec.update(message=d.message, rejected=d.reason.name,
                       data=cap.data[i, : cap.dlc[i]].tobytes().hex().upper())  # fmt: skip
        else:
            name, cols = layout.by_type[type(d)]
            rec.update(message=name, signals={n: v for n, v, _ in _signals(d, cols, int(cap.data[i, 0]))})
        yield json.dumps(rec)
