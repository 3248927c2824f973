"""Intrusion detection on what one node receives: timing, counters and authentication.

Both nodes keep one :class:`IntrusionDetector` (pure: no I/O, no clock; the node passes
its time). The way CAN intrusion detection systems flag injection, three signs:

* ``TOO_FAST``: a periodic identifier arrives faster than its DBC cycle time. A token
  bucket per identifier: one token per cycle time of the node's time, at most
  ``BURST_S`` worth; each frame (accepted or not) takes one, and an empty bucket is an
  event. A node reading a backlog after a stall gets its frames in a burst, but never
  more on average than were sent, so genuine traffic never empties it; an injector
  sending at the genuine rate doubles the rate and empties it within ``BURST_S``.
* ``COUNTER_CLASH``: two frames of an E2E message close together (within the last
  ``CLASH_WINDOW`` with a good CRC), with the same alive counter and different data: two
  senders of one identifier. One sender's consecutive frames never share a counter.
* ``AUTH_BURST``: ``AUTH_BURST_COUNT`` SecOC failures (bad MAC or stale freshness) of one
  identifier within ``AUTH_BURST_S``.

Each (identifier, kind) is reported once as an event (then counted); ``report()`` is
what summary.json holds. The node's time is the wall clock in real time and the frames'
sequence time in lockstep, so the cycle-time rule holds in both.
"""

from __future__ import annotations

from typing import Final

from .codec import Codec, Rejected, Rejection
from .messages import IdsKind

BURST_S: Final = 0.5  # a periodic identifier may run this far ahead of its cycle
CLASH_WINDOW: Final = 4  # frames; one sender's last 4 counters are all different
AUTH_BURST_COUNT: Final = 3
AUTH_BURST_S: Final = 1.0
_NO_CRC: Final = frozenset({Rejection.BAD_CRC, Rejection.WRONG_DLC})  # the counter byte means nothing
_AUTH: Final = frozenset({Rejection.BAD_MAC, Rejection.STALE_FRESHNESS})
_TOO_FAST: Final = IdsKind.TOO_FAST
_CLASH: Final = IdsKind.COUNTER_CLASH
_BURST: Final = IdsKind.AUTH_BURST


class _Track:
    """Per identifier: the token bucket, the last good-CRC frame, recent SecOC failures."""

    __slots__ = ("cycle_s", "capacity", "tokens", "t_last", "by_counter", "seen_at", "n", "e2e", "fails")

    def __init__(self, cycle_s: float, e2e: bool) -> None:
        self.cycle_s = cycle_s
        self.capacity = max(BURST_S / cycle_s, 10.0) if cycle_s > 0 else 0.0
        self.tokens = self.capacity
        self.t_last: float | None = None
        # The last good-CRC frame with each alive counter value, and when (in good-CRC frames):
        # one look per frame instead of a scan of the window.
        self.by_counter: list[bytes] = [b""] * 16
        self.seen_at: list[int] = [-CLASH_WINDOW - 1] * 16
        self.n = 0
        self.e2e = e2e
        self.fails: list[float] = []


class IntrusionDetector:
    """Watches every frame a node receives (see the module doc)."""

    def __init__(self, codec: Codec, ids: tuple[int, ...]) -> None:
        self._tracks: dict[int, _Track] = {}
        for fid in ids:
            spec = codec.spec(fid)
            self._tracks[fid] = _Track(spec.cycle_time_ms / 1000.0, spec.e2e is not None)
        self.counts: dict[tuple[int, IdsKind], int] = {}
        self.events = 0  # distinct (identifier, kind) pairs seen, as EcuDiag.IdsEvents
        self.last: tuple[int, IdsKind] = (0, IdsKind.NONE)

    def _flag(self, fid: int, kind: IdsKind) -> None:
        key = (fid, kind)
        n = self.counts.get(key, 0)
        if n == 0:
            self.events += 1
        self.counts[key] = n + 1
        self.last = key

    def frame(self, fid: int, data: bytes | bytearray, t_s: float, result: object) -> None:
        """One received frame of identifier ``fid`` at the node's time ``t_s``, and what the
        receiver made of it (a frame, a ``Rejected``, or None)."""
        tr = self._tracks.get(fid)
        if tr is None:
            return
        if tr.cycle_s > 0:
            if tr.t_last is not None and t_s > tr.t_last:
                tr.tokens = min(tr.capacity, tr.tokens + (t_s - tr.t_last) / tr.cycle_s)
            if tr.t_last is None or t_s > tr.t_last:
                tr.t_last = t_s
            tr.tokens -= 1.0
            if tr.tokens < 0.0:
                tr.tokens = 0.0
                self._flag(fid, _TOO_FAST)
        reason = result.reason if isinstance(result, Rejected) else None
        if tr.e2e and reason not in _NO_CRC and len(data) >= 2:
            cur = data if isinstance(data, bytes) else bytes(data)
            ctr = cur[1] & 0x0F
            n = tr.n
            if n - tr.seen_at[ctr] <= CLASH_WINDOW and tr.by_counter[ctr] != cur:
                self._flag(fid, _CLASH)
            tr.by_counter[ctr] = cur
            tr.seen_at[ctr] = n
            tr.n = n + 1
        if reason in _AUTH:
            fails = tr.fails
            fails.append(t_s)
            while fails and fails[0] < t_s - AUTH_BURST_S:
                fails.pop(0)
            if len(fails) >= AUTH_BURST_COUNT:
                self._flag(fid, _BURST)
                fails.clear()

    def report(self) -> dict[str, dict[str, int]]:
        """Events by identifier (``"0x0B0"``) and kind, with how often each was seen."""
        out: dict[str, dict[str, int]] = {}
        for (fid, kind), n in sorted(self.counts.items(), key=lambda kv: (kv[0][0], kv[0][1].value)):
            out.setdefault(f"0x{fid:03X}", {})[kind.name] = n
        return out
