"""What the ECU's control loop tells its diagnostic task: one snapshot of the live values,
fault flags, counters and fault memory, on a page of shared memory.

The UDS server runs in a task of its own (``ecu.diag_task``, a process the control loop
preempts, as an ECU's diagnostic manager runs in a low-priority OS task). It reads the
ECU's state only through this board: the shell publishes a ``snapshot`` of the node after
each batch of frames, once the answer is out (``EcuShell``), and the task reads the newest
whole one as a ``DiagView`` at each request.

The page is an anonymous shared mapping (``mmap``), made before the task is forked, and a
sequence lock: the one writer makes the counter odd, writes the body, makes it even; a
reader retries when the counter was odd or changed while it read. The writer never waits
for a reader, so a tester can never hold up a period. The counter is one aligned 8-byte
store and load (a ``memoryview`` item), not a ``struct`` pack: ``pack_into`` zeroes its
bytes before it writes them, and a reader that met two such zeros mid-write took a torn
body for a whole one (``tests/test_uds.py``). Publishing costs one ``struct`` pack of
``len(FIELDS) + len(REASONS) + 2 * len(DTC_FAULTS)`` doubles.
"""

from __future__ import annotations

import mmap
import struct
import time
from typing import TYPE_CHECKING, Final

from .dtcs import DTC_FAULTS, REASONS

if TYPE_CHECKING:
    from .bus_node import EcuNode

# The snapshot's scalars, in order; then the per-reason rejection counts (REASONS) and
# each DTC fault's (count, last report t [s]) (DTC_FAULTS).
FIELDS: Final = ("published", "has_output", "speed_mps", "slip", "slip_target", "mode", "sliding_var", "gain_k",
                 "saturated", "fault_flags", "fallback", "timeouts", "late_periods", "error_frames", "handled",
                 "rejected_total", "period_time_s")  # fmt: skip
_N: Final = len(FIELDS) + len(REASONS) + 2 * len(DTC_FAULTS)
_SEQ_BYTES: Final = 8
_BODY: Final = struct.Struct(f"={_N}d")
READ_TRIES: Final = 100_000  # a write takes microseconds, once a period: a reader retries a few times at most


def snapshot(node: EcuNode) -> list[float]:
    """The node's diagnostic state as the board's doubles (FIELDS, REASONS, DTC_FAULTS)."""
    out, sup = node.last_out, node.supervisor
    if out is None:
        live = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    else:
        live = [1.0, out.estimate.x1 * node.r_w, out.slip_est, out.slip_target, float(int(out.mode)), out.s,
                out.k_gain, 1.0 if out.saturated else 0.0]  # fmt: skip
    values = [1.0, *live, float(int(sup.fault_flags)), 1.0 if sup.fallback else 0.0, float(sup.timeouts),
              float(sup.late_periods), float(sup.error_frames), float(node.handled), float(node.rejected_total),
              node.period_time_s]  # fmt: skip
    rejections = node.rejections
    for r in REASONS:
        values.append(float(rejections.get(r, 0)))
    records = node.memory.records
    for name in DTC_FAULTS:
        rec = records.get(name)
        if rec is None:
            values.append(0.0)
            values.append(0.0)
        else:
            values.append(float(rec.count))
            values.append(rec.last_s)
    return values


class DiagView:
    """One snapshot as the UDS server reads it (see FIELDS; ``records`` by fault name)."""

    def __init__(self, values: tuple[float, ...] | list[float]) -> None:
        self.values = v = tuple(values)
        self.published = v[0] > 0.0  # False: the ECU has published nothing yet
        self.has_output = v[1] > 0.0  # a period has been computed
        self.speed_mps, self.slip, self.slip_target = v[2], v[3], v[4]
        self.mode = int(v[5])
        self.sliding_var, self.gain_k, self.saturated = v[6], v[7], v[8] > 0.0
        self.fault_flags, self.fallback = int(v[9]), v[10] > 0.0
        self.timeouts, self.late_periods, self.error_frames = int(v[11]), int(v[12]), int(v[13])
        self.handled, self.rejected_total, self.period_time_s = int(v[14]), int(v[15]), v[16]
        k = len(FIELDS)
        self.rejections = {r: int(v[k + i]) for i, r in enumerate(REASONS)}
        k += len(REASONS)
        self.records = {f: (int(v[k + 2 * i]), v[k + 2 * i + 1]) for i, f in enumerate(DTC_FAULTS)}

    @classmethod
    def of(cls, node: EcuNode) -> DiagView:
        """The node's state now, without a board (a server fed by hand, the tests)."""
        return cls(snapshot(node))


class DiagBoard:
    """The shared page: ``publish`` in the control loop, ``read`` in the diagnostic task."""

    def __init__(self) -> None:
        self.page = mmap.mmap(-1, _SEQ_BYTES + _BODY.size)  # anonymous and shared: a forked child sees it
        self.seq = memoryview(self.page)[:_SEQ_BYTES].cast("Q")  # the counter: seq[0]
        self._seq = 0
        self.publish([0.0] * _N)

    def publish(self, values: list[float]) -> None:
        """Write one snapshot (the one writer: the ECU's control loop)."""
        seq = self.seq
        self._seq += 1
        seq[0] = self._seq  # odd: a write in progress
        _BODY.pack_into(self.page, _SEQ_BYTES, *values)
        self._seq += 1
        seq[0] = self._seq

    def publish_node(self, node: EcuNode) -> None:
        self.publish(snapshot(node))

    def read(self) -> DiagView:
        """The newest whole snapshot (retried while a write is in progress)."""
        page, counter = self.page, self.seq
        for _ in range(READ_TRIES):
            seq = counter[0]
            if not seq & 1:
                body = _BODY.unpack_from(page, _SEQ_BYTES)
                if counter[0] == seq:
                    return DiagView(body)
            time.sleep(0)  # the writer is mid-write: let it finish
        raise RuntimeError("the diagnostic board is being written without end")
