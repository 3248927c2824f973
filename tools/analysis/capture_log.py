"""Captures: reading one into typed, decoded records, pairing each ``WheelSpeed`` with the
``BrakeCmd`` answering it, and checking the capture against the bus contract.

A capture is what python-can's ``can.Logger`` wrote from a sniffing socket (candump
``.log`` by default, ``.asc`` or ``.blf``); it is read back with ``can.LogReader``. Its
timestamps are the receive times of that one socket, as candump's are, and the capture's
order is its receive order, so "before" below means "earlier in the capture".

    cap = read_capture("out/run/capture.log")
    report = check_capture(cap)          # CRCs, seq contiguity, one answer per period
    ws = cap.track("WheelSpeed")         # accepted frames, decoded, with numpy columns
    w = ws.signal("WheelSpeedMeas")      # rad/s, one value per accepted frame

Frames are decoded with the stateless :meth:`dbc.Codec.decode` (DLC, E2E CRC, ranges; no
counter check, which needs a receiver's state). Sequence numbers are read straight from
the payload words with numpy (the DBC gives their bit position), so pairing and the seq
checks stay vectorised: a 60 s capture at 1 ms (~200k frames) reads and checks in seconds.
"""

from __future__ import annotations

from collections import Counter
import io
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import can
import numpy as np

from dbc import SEQ_MODULO, Codec, Frame, LayoutError, Rejected, Rejection, get_codec, load_database, unwrap
from tools.errors import BenchError

ACCEPTED = -1  # Capture.reason of a frame the codec decoded
REASONS: tuple[Rejection, ...] = tuple(Rejection)  # Capture.reason indexes this
# Periods this close to either end of the capture may have lost their partner to the
# capture's start or stop rather than to the bus; they are reported apart, not failed.
EDGE_PERIODS = 2
MAX_EXAMPLES = 10  # seq numbers quoted per finding


class CaptureError(BenchError):
    """A capture that is missing, in an unknown format, or cannot be parsed."""


@dataclass(frozen=True, eq=False)
class Capture:
    """Every data frame of a capture, in receive order, with its stateless decode.

    Arrays have one row per data frame (error and remote frames are only counted).
    """

    path: Path | None
    t_s: np.ndarray  # float64 receive timestamps as the writer stored them [s]
    t_us: np.ndarray  # int64 the same, rounded to the 1 us resolution of .log and .asc
    arbitration_id: np.ndarray  # uint32
    is_extended: np.ndarray  # bool
    dlc: np.ndarray  # uint8
    data: np.ndarray  # (n, 8) uint8, zero-padded
    reason: np.ndarray  # int8: ACCEPTED or an index into REASONS
    decoded: tuple[Frame | Rejected, ...]
    codec: Codec
    error_frames: int = 0
    remote_frames: int = 0
    fd_frames: int = 0  # CAN FD data frames among the rows (the secured messages are FD)
    format_mismatch: int = 0  # data frames whose FD/classic format is not their message's
    skipped: tuple[tuple[int, str], ...] = ()  # (line number, why) of unparsable lines

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame."""
        return float(self.t_s[-1] - self.t_s[0]) if len(self) else 0.0

    @property
    def words(self) -> np.ndarray:
        """The payloads as little-endian 64-bit words (Intel signals are shifts and masks of it)."""
        return self.data.view("<u8")[:, 0]

    def indices(self, message: str) -> np.ndarray:
        """Capture positions of every frame with ``message``'s identifier, decoded or not."""
        spec = self.codec.spec(message)
        return np.flatnonzero((self.arbitration_id == spec.frame_id) & ~self.is_extended)

    def crc_good(self, message: str) -> np.ndarray:
        """Positions of the frames of ``message`` whose payload can be trusted: accepted, or
        rejected only for a value out of range (DLC and CRC were good)."""
        idx = self.indices(message)
        r = self.reason[idx]
        return idx[(r == ACCEPTED) | (r == REASONS.index(Rejection.OUT_OF_RANGE))]

    def raw_field(self, message: str, field_name: str, index: np.ndarray) -> np.ndarray:
        """Raw unsigned value of one field of ``message`` at capture positions ``index``."""
        f = next(f for f in self.codec.spec(message).fields if f.name == field_name)
        return (self.words[index] >> np.uint64(f.shift)) & np.uint64(f.mask)

    def seq_numbers(self, message: str) -> tuple[np.ndarray, np.ndarray]:
        """(positions, 16-bit seq) of the CRC-good frames of an E2E message with a ``seq``."""
        idx = self.crc_good(message)
        return idx, self.raw_field(message, "seq", idx).astype(np.int64)

    def track(self, message: str) -> MessageTrack:
        """The accepted (decoded) frames of one message."""
        idx = self.indices(message)
        idx = idx[self.reason[idx] == ACCEPTED]
        return MessageTrack(message, idx, self.t_s[idx], tuple(self.decoded[i] for i in idx), self.codec)


@dataclass(frozen=True, eq=False)
class MessageTrack:
    """The accepted frames of one message: capture positions, times, decoded NamedTuples."""

    name: str
    index: np.ndarray
    t_s: np.ndarray
    frames: tuple[Any, ...]
    codec: Codec

    def __len__(self) -> int:
        return len(self.frames)

    def field(self, name: str) -> np.ndarray:
        """One NamedTuple field as float64 (enums and flags as their integer values)."""
        spec = self.codec.spec(self.name)
        pos = spec.frame_type._fields.index(name)
        return np.fromiter((fr[pos] for fr in self.frames), dtype=np.float64, count=len(self.frames))

    def signal(self, dbc_name: str) -> np.ndarray:
        """One signal by its DBC name (``WheelSpeedMeas``), physical units, float64."""
        for f in self.codec.spec(self.name).fields:
            if f.signal.name == dbc_name:
                return self.field(f.name)
        raise KeyError(f"{self.name} has no decoded signal {dbc_name!r}")


def load_codec(dbc_path: str | Path | None = None) -> Codec:
    """The codec of ``dbc_path`` (a version of the contract), or of the packaged DBC."""
    if dbc_path is None:
        return get_codec()
    path = Path(dbc_path)
    if not path.is_file():
        raise BenchError(f"{path}: no such DBC file")
    try:
        return Codec(load_database(path))
    except LayoutError as exc:
        raise BenchError(f"{path}: not a version of the abs-bench contract ({_one_line(exc)})") from None
    except Exception as exc:  # noqa: BLE001 - cantools' parse errors have many types
        raise BenchError(f"{path}: not a loadable DBC ({_one_line(exc)})") from None


def _log_lines(path: Path, skipped: list[tuple[int, str]], strict: bool) -> Iterator[can.Message]:
    """A candump .log line by line through python-can's own parser (``CanutilsLogReader``),
    so that one truncated or garbled line costs that line only: it is skipped and noted
    with its number (``strict``: refused, naming it)."""
    with open(path, errors="replace") as fh:
        for n, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            try:
                yield from can.io.CanutilsLogReader(io.StringIO(line))
            except Exception as exc:  # noqa: BLE001 - whatever the parser makes of a garbled line
                if strict:
                    raise CaptureError(f"{path}:{n}: unparsable line ({_one_line(exc)}); without --strict it is skipped") from None
                skipped.append((n, _one_line(exc)))


def read_capture(path: str | Path, codec: Codec | None = None, *, strict: bool = False) -> Capture:
    """Read a capture with python-can's readers (format by suffix) and decode every frame.

    A candump ``.log`` is read line by line: unparsable lines are skipped and listed in
    ``Capture.skipped`` with their numbers (``strict``: the first one is refused instead).
    Raises :class:`CaptureError` (one line) for a missing file, an unknown format, a file
    python-can cannot parse, or one without a single CAN frame.
    """
    path = Path(path)
    if not path.is_file():
        raise CaptureError(f"{path}: no such capture file")
    if path.suffix == ".log":
        skipped: list[tuple[int, str]] = []
        cap = capture_from_messages(_log_lines(path, skipped, strict), codec, path)
        cap = replace(cap, skipped=tuple(skipped))
        if len(cap) == 0:
            raise CaptureError(f"{path}: no CAN frames in it (empty, or not a .log capture)")
        return cap
    try:
        reader = can.LogReader(path)
    except ValueError as exc:  # python-can's answer to an unknown suffix
        raise CaptureError(f"{path}: {_one_line(exc)} (captures are .log, .asc or .blf)") from None
    except Exception as exc:  # noqa: BLE001 - readers parse headers of untrusted files here
        raise CaptureError(f"{path}: not a readable {path.suffix} capture ({_one_line(exc)})") from None
    try:
        with reader:
            cap = capture_from_messages(reader, codec, path)
    except CaptureError:
        raise
    except Exception as exc:  # noqa: BLE001 - any parser failure is a malformed file to the user
        raise CaptureError(f"{path}: not a readable {path.suffix} capture ({_one_line(exc)})") from None
    if len(cap) == 0:
        raise CaptureError(f"{path}: no CAN frames in it (empty, or not a {path.suffix} capture)")
    return cap


def capture_from_messages(
    messages: Iterable[can.Message], codec: Codec | None = None, path: Path | None = None
) -> Capture:
    """A :class:`Capture` of python-can messages in receive order (for tests and live use)."""
    codec = codec or get_codec()
    decode = codec.decode
    reason_of = {r: i for i, r in enumerate(REASONS)}
    t: list[float] = []
    ids: list[int] = []
    ext: list[bool] = []
    dlcs: list[int] = []
    reasons: list[int] = []
    decoded: list[Frame | Rejected] = []
    payload = bytearray()
    errors = remotes = fds = mismatched = 0
    for m in messages:
        if m.is_error_frame:
            errors += 1
            continue
        if m.is_remote_frame:
            remotes += 1
            continue
        data = bytes(m.data)
        fds += m.is_fd
        try:
            spec = None if m.is_extended_id else codec.spec(m.arbitration_id)
        except KeyError:
            spec = None
        if spec is not None and spec.is_fd != bool(m.is_fd):
            mismatched += 1  # e.g. an FD frame on a classic message's ID: not that message
            d: Frame | Rejected = Rejected(m.arbitration_id, Rejection.WRONG_DLC, spec.name)
            t.append(m.timestamp)
            ids.append(m.arbitration_id)
            ext.append(m.is_extended_id)
            dlcs.append(len(data))
            payload += data[:8].ljust(8, b"\0")
            decoded.append(d)
            reasons.append(reason_of[d.reason])
            continue
        t.append(m.timestamp)
        ids.append(m.arbitration_id)
        ext.append(m.is_extended_id)
        dlcs.append(m.dlc)
        payload += data[:8].ljust(8, b"\0")
        d = decode(m.arbitration_id, data, m.is_extended_id)
        decoded.append(d)
        reasons.append(reason_of[d.reason] if isinstance(d, Rejected) else ACCEPTED)
    t_s = np.asarray(t, dtype=np.float64)
    return Capture(
        path=path,
        t_s=t_s,
        t_us=np.rint(t_s * 1e6).astype(np.int64),
        arbitration_id=np.asarray(ids, dtype=np.uint32),
        is_extended=np.asarray(ext, dtype=bool),
        dlc=np.asarray(dlcs, dtype=np.uint8),
        data=np.frombuffer(bytes(payload), dtype=np.uint8).reshape(-1, 8),
        reason=np.asarray(reasons, dtype=np.int8),
        decoded=tuple(decoded),
        codec=codec,
        error_frames=errors,
        remote_frames=remotes,
        fd_frames=fds,
        format_mismatch=mismatched,
    )


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


# --- sequence numbers and pairing ---------------------------------------------------------


def match_answers(req_pos: np.ndarray, req_seq: np.ndarray, ans_pos: np.ndarray, ans_seq: np.ndarray,
                  n_frames: int) -> np.ndarray:  # fmt: skip
    """The request each answer answers (index into the requests, -1 for none), vectorised.

    Positions are capture indices in receive order (both ascending), seqs the raw 16-bit
    values. An answer answers the newest request before it with the same seq value, which
    is right across any number of wraps (a value recurs only 65536 periods later); a match
    more than half the seq range behind the newest request is a stale seq, not an answer.
    The one pairing rule of the bench: the capture checks, the latency tool and the
    benchmark's round trips all pair through it.
    """
    req_seq = np.asarray(req_seq, dtype=np.int64)
    ans_seq = np.asarray(ans_seq, dtype=np.int64)
    # Sort requests by (seq value, position) in one int64 key; for each answer the key
    # (its seq, its position) then lands just after the newest request it may answer.
    stride = np.int64(n_frames + 1)
    keys = req_seq * stride + req_pos
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    j = np.searchsorted(sorted_keys, ans_seq * stride + ans_pos, side="right") - 1
    hit = j >= 0
    hit[hit] = sorted_keys[j[hit]] // stride == ans_seq[hit]
    answers = np.full(len(ans_pos), -1, dtype=np.int64)
    answers[hit] = order[j[hit]]
    newest = np.searchsorted(req_pos, ans_pos) - 1  # the newest request before each answer
    answers[hit & (newest - answers >= SEQ_MODULO // 2)] = -1
    return answers


@dataclass(frozen=True, eq=False)
class Pairing:
    """Control periods (one per WheelSpeed seq) and the BrakeCmds that answer them.

    A repeated WheelSpeed (same seq as the frame before it) belongs to the same period:
    the ECU answers the first and rejects the repeat as a repeated E2E counter. Each
    BrakeCmd answers the most recent period before it with the same 16-bit seq value,
    which is right across any number of wraps (the same value recurs only 65536 periods
    later); a match more than half the seq range back is a stale seq, not an answer.
    """

    period_index: np.ndarray  # capture position of each period's first WheelSpeed
    period_seq: np.ndarray  # its unwrapped seq
    answers: np.ndarray  # BrakeCmds answering each period
    answer_index: np.ndarray  # capture position of the first of them, -1 if none
    bc_index: np.ndarray  # capture position of each CRC-good BrakeCmd
    bc_period: np.ndarray  # the period it answers, -1 for an unknown seq
    reaction_us: np.ndarray  # first answer - WheelSpeed, per answered period, in order

    @property
    def answered(self) -> np.ndarray:
        return self.answers > 0


def pair_answers(cap: Capture) -> Pairing:
    """Pair every WheelSpeed period with its BrakeCmds (vectorised; see :class:`Pairing`)."""
    ws_idx, ws_raw = cap.seq_numbers("WheelSpeed")
    bc_idx, bc_raw = cap.seq_numbers("BrakeCmd")
    unwrapped = unwrap(ws_raw)
    first = np.ones(len(unwrapped), dtype=bool)
    first[1:] = np.diff(unwrapped) != 0
    p_idx, p_raw, p_seq = ws_idx[first], ws_raw[first], unwrapped[first]

    bc_period = match_answers(p_idx, p_raw, bc_idx, bc_raw, len(cap))

    known = bc_period >= 0
    answers = np.bincount(bc_period[known], minlength=len(p_idx))
    answer_index = np.full(len(p_idx), -1, dtype=np.int64)
    periods, first_answer = np.unique(bc_period[known], return_index=True)  # bc_idx is ascending
    answer_index[periods] = bc_idx[known][first_answer]
    answered = answer_index >= 0
    reaction = (cap.t_us[answer_index[answered]] - cap.t_us[p_idx[answered]]).astype(np.float64)
    return Pairing(p_idx, p_seq, answers, answer_index, bc_idx, bc_period, reaction)


# --- the check ----------------------------------------------------------------------------


@dataclass(frozen=True)
class SeqReport:
    """Contiguity of WheelSpeed_Seq over the capture (CRC-good frames, unwrapped)."""

    frames: int
    first: int | None  # 16-bit values as on the bus
    last: int | None
    wraps: int  # 65535 -> 0 crossings
    gaps: int  # places where seq skipped ahead
    missing: int  # seq values skipped in all
    duplicates: int  # frames repeating the seq before them
    backwards: int  # steps back (reordering, or a plant restart)
    gap_examples: tuple[tuple[int, int], ...] = ()  # (seq before the gap, values missing)

    @property
    def contiguous(self) -> bool:
        return self.gaps == 0 and self.duplicates == 0 and self.backwards == 0


@dataclass(frozen=True)
class PairingReport:
    """Counts of the WheelSpeed -> BrakeCmd pairing."""

    periods: int
    answered: int
    unanswered: int  # failures: periods without a BrakeCmd
    unanswered_at_end: int  # not failures: sent in the last EDGE_PERIODS before the capture stopped
    duplicate_answers: int  # BrakeCmds beyond the first for one period
    unknown_answers: int  # BrakeCmds whose seq no WheelSpeed before them carried
    answers_before_start: int  # not failures: such BrakeCmds in the first EDGE_PERIODS
    unanswered_examples: tuple[int, ...] = ()  # 16-bit seq values
    unknown_examples: tuple[int, ...] = ()


@dataclass(frozen=True)
class CaptureReport:
    """What :func:`check_capture` found; ``failures`` empty means the capture passed."""

    path: str | None
    frames: int
    duration_s: float
    counts: dict[str, int]  # frames per DBC message, decoded or not
    unknown_ids: dict[str, int]  # identifier as candump writes it (3 hex digits standard, 8 extended) -> frames
    rejections: dict[str, dict[str, int]]  # message -> Rejection name -> frames
    error_frames: int
    seq: SeqReport
    pairing: PairingReport
    failures: tuple[str, ...] = ()
    # frames by class: classic and FD data frames, remote and error frames, data frames in
    # the wrong format for their message (counted as that message's WRONG_DLC)
    frame_classes: dict[str, int] | None = None
    skipped_lines: tuple[tuple[int, str], ...] = ()  # unparsable lines of a .log (line number, why)

    @property
    def ok(self) -> bool:
        return not self.failures

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data (``failures`` and ``ok`` included)."""
        return {**asdict(self), "ok": self.ok, "seq_contiguous": self.seq.contiguous}


def format_id(arbitration_id: int, is_extended: bool) -> str:
    """An identifier as candump writes it: 3 hex digits standard, 8 extended."""
    return f"0x{arbitration_id:08X}" if is_extended else f"0x{arbitration_id:03X}"


def seq_report(seq_raw: np.ndarray) -> SeqReport:
    """Contiguity of a stream of 16-bit sequence numbers in receive order."""
    if len(seq_raw) == 0:
        return SeqReport(0, None, None, 0, 0, 0, 0, 0)
    u = unwrap(seq_raw)
    step = np.diff(u)
    at = np.flatnonzero(step > 1)
    examples = tuple((int(seq_raw[i]), int(step[i] - 1)) for i in at[:MAX_EXAMPLES])
    wraps = int(np.count_nonzero((step > 0) & (seq_raw[1:] < seq_raw[:-1])))
    return SeqReport(
        frames=len(u), first=int(seq_raw[0]), last=int(seq_raw[-1]), wraps=wraps,
        gaps=len(at), missing=int((step[at] - 1).sum()), duplicates=int(np.count_nonzero(step == 0)),
        backwards=int(np.count_nonzero(step < 0)), gap_examples=examples,
    )  # fmt: skip


def pairing_report(cap: Capture, pairing: Pairing) -> PairingReport:
    """Counts of :func:`pair_answers`, with the capture's edges set apart."""
    edge_s = EDGE_PERIODS * cap.codec.spec("WheelSpeed").cycle_time_ms * 1e-3
    end_s = cap.t_s[-1] - edge_s if len(cap) else 0.0
    start_s = cap.t_s[0] + edge_s if len(cap) else 0.0
    missing = ~pairing.answered
    at_end = missing & (cap.t_s[pairing.period_index] > end_s)
    unanswered = missing & ~at_end
    unknown = pairing.bc_period < 0
    before_start = unknown & (cap.t_s[pairing.bc_index] < start_s)
    unknown &= ~before_start
    seq16 = pairing.period_seq % SEQ_MODULO
    return PairingReport(
        periods=len(pairing.period_index),
        answered=int(np.count_nonzero(pairing.answered)),
        unanswered=int(np.count_nonzero(unanswered)),
        unanswered_at_end=int(np.count_nonzero(at_end)),
        duplicate_answers=int(np.clip(pairing.answers - 1, 0, None).sum()),
        unknown_answers=int(np.count_nonzero(unknown)),
        answers_before_start=int(np.count_nonzero(before_start)),
        unanswered_examples=tuple(int(s) for s in seq16[unanswered][:MAX_EXAMPLES]),
        unknown_examples=tuple(
            int(s) for s in cap.raw_field("BrakeCmd", "seq", pairing.bc_index[unknown][:MAX_EXAMPLES])
        ),
    )


def check_capture(cap: Capture, pairing: Pairing | None = None) -> CaptureReport:
    """Check a capture against the contract: every E2E CRC good (and every DLC and value),
    WheelSpeed_Seq contiguous, every WheelSpeed answered by exactly one BrakeCmd with its seq.

    Unknown identifiers are reported but do not fail the check (fault injection sends them).
    """
    counts: dict[str, int] = {}
    rejections: dict[str, dict[str, int]] = {}
    for spec in cap.codec.specs:
        idx = cap.indices(spec.name)
        counts[spec.name] = len(idx)
        per_reason = np.bincount(cap.reason[idx] + 1, minlength=len(REASONS) + 1)[1:]  # +1: ACCEPTED is -1
        if per_reason.any():
            rejections[spec.name] = {REASONS[k].name: int(n) for k, n in enumerate(per_reason) if n}
    unknown = cap.reason == REASONS.index(Rejection.UNKNOWN_ID)
    unknown_ids = Counter(
        format_id(int(i), bool(e)) for i, e in zip(cap.arbitration_id[unknown], cap.is_extended[unknown])
    )
    pairing = pairing or pair_answers(cap)
    seq = seq_report(cap.seq_numbers("WheelSpeed")[1])
    pairs = pairing_report(cap, pairing)

    failures = []
    if pairs.periods == 0:
        failures.append("no WheelSpeed frame with a good CRC in the capture")
    for reason in (Rejection.BAD_CRC, Rejection.WRONG_DLC, Rejection.OUT_OF_RANGE):
        per = {m: r[reason.name] for m, r in rejections.items() if reason.name in r}
        if per:
            detail = ", ".join(f"{m} {n}" for m, n in per.items())
            failures.append(f"{sum(per.values())} frames with a {reason.value} ({detail})")
    if not seq.contiguous:
        failures.append(f"WheelSpeed_Seq not contiguous: {seq.gaps} gaps ({seq.missing} seq missing), "
                        f"{seq.duplicates} repeated, {seq.backwards} steps back")  # fmt: skip
    if pairs.unanswered:
        failures.append(f"{pairs.unanswered} WheelSpeed periods without a BrakeCmd "
                        f"(seq {_examples(pairs.unanswered_examples, pairs.unanswered)})")  # fmt: skip
    if pairs.duplicate_answers:
        failures.append(f"{pairs.duplicate_answers} extra BrakeCmds answering a period already answered")
    if pairs.unknown_answers:
        failures.append(f"{pairs.unknown_answers} BrakeCmds answering a seq no WheelSpeed carried "
                        f"(seq {_examples(pairs.unknown_examples, pairs.unknown_answers)})")  # fmt: skip
    return CaptureReport(
        path=None if cap.path is None else str(cap.path),
        frames=len(cap),
        duration_s=cap.duration_s,
        counts=counts,
        unknown_ids=dict(sorted(unknown_ids.items())),
        rejections=rejections,
        error_frames=cap.error_frames,
        seq=seq,
        pairing=pairs,
        failures=tuple(failures),
        frame_classes={"classic": len(cap) - cap.fd_frames, "fd": cap.fd_frames, "remote": cap.remote_frames,
                       "error": cap.error_frames, "format_mismatch": cap.format_mismatch},  # fmt: skip
        skipped_lines=cap.skipped,
    )


def _examples(values: tuple[int, ...], total: int) -> str:
    text = ", ".join(str(v) for v in values)
    return text + (", ..." if total > len(values) else "")


def format_report(report: CaptureReport) -> str:
    """The report as a few lines of text for the terminal."""
    lines = [f"{report.path or 'capture'}: {report.frames} frames over {report.duration_s:.3f} s"]
    lines.append("frames: " + ", ".join(f"{m} {n}" for m, n in report.counts.items()))
    if report.unknown_ids:
        lines.append("unknown IDs: " + ", ".join(f"{i} x{n}" for i, n in report.unknown_ids.items()))
    if report.frame_classes:
        lines.append("frame classes: " + ", ".join(f"{k} {n}" for k, n in report.frame_classes.items()))
    if report.skipped_lines:
        lines.append(f"skipped {len(report.skipped_lines)} unparsable lines: "
                     + ", ".join(str(n) for n, _ in report.skipped_lines[:10])
                     + (", ..." if len(report.skipped_lines) > 10 else ""))  # fmt: skip
    for m, r in report.rejections.items():
        lines.append(f"rejected {m}: " + ", ".join(f"{k} {n}" for k, n in r.items()))
    s, p = report.seq, report.pairing
    lines.append(f"WheelSpeed_Seq {s.first} .. {s.last}, {s.wraps} wraps: "
                 + ("contiguous" if s.contiguous else f"{s.gaps} gaps ({s.missing} missing), "
                    f"{s.duplicates} repeated, {s.backwards} steps back"))  # fmt: skip
    lines.append(f"pairing: {p.periods} periods, {p.answered} answered, {p.unanswered} unanswered "
                 f"(+{p.unanswered_at_end} at the end), {p.duplicate_answers} duplicate answers, "
                 f"{p.unknown_answers} answers to an unknown seq (+{p.answers_before_start} at the start)")  # fmt: skip
    lines.extend(f"FAIL {f}" for f in report.failures)
    lines.append("check: " + ("ok" if report.ok else f"{len(report.failures)} failures"))
    return "\n".join(lines)
