"""The period sequence number of the bus contract: 16 bits that wrap (WheelSpeed_Seq,
VehicleSpeedRef_Seq, BrakeCmd_Seq).

One rule everywhere (the ECU's period time, the join of the nodes' records, the capture
checks): a step between two sequence numbers is their difference taken modulo 2**16 into
[-2**15, 2**15), so 65535 -> 0 is +1 and a repeat or a step back stays a step back.
"""

from __future__ import annotations

from typing import Final

import numpy as np

SEQ_MODULO: Final = 1 << 16
_HALF: Final = SEQ_MODULO >> 1


def seq_step(new: int, old: int) -> int:
    """The signed number of periods from sequence number ``old`` to ``new``."""
    return (new - old + _HALF) % SEQ_MODULO - _HALF


def unwrap(seq: np.ndarray) -> np.ndarray:
    """Sequence numbers in arrival order made monotonic across wraps (``seq_step`` per step)."""
    seq = np.asarray(seq, dtype=np.int64)
    if seq.size == 0:
        return seq
    steps = (np.diff(seq) + _HALF) % SEQ_MODULO - _HALF  # seq_step, element-wise
    return seq[0] + np.concatenate(([0], np.cumsum(steps)))
