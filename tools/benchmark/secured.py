"""The authenticated driver: the reaction stage's periods with SecOC, made as they are sent.

``roundtrip.request_messages`` makes every frame ahead of the run, which an authenticated
frame cannot be: its freshness is its send time (``dbc.secoc``, TIME_US), and a receiver
refuses one older than ``MAX_AGE_S``. So :class:`SecuredPeriods` holds the typed frames
and encodes a period's VehicleSpeedRef and WheelSpeed with the SecOC transmitter only when
the driver takes it (``roundtrip.drive`` iterates it as it sends), both with the same
freshness clock reading, before either is sent, so the gap between the two frames stays
what it is without SecOC. The driver holds the run's key (``tools.rig.bench_control.run_key``:
a fresh key file in the bench's output directory, as ``abs-bench keygen`` makes it), and
``abs-ecu --key-file`` verifies the frames and authenticates its BrakeCmd.

The unauthenticated peers keep the list made ahead: their driver's cost per period does
not change.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import overload

import can

import dbc

from .inputs import OfflineInputs
from .roundtrip import request_frames

Period = tuple[can.Message, can.Message]


class SecuredPeriods(Sequence[Period]):
    """Periods 0..n-1 as ``request_messages`` gives them, authenticated when taken."""

    def __init__(self, inputs: OfflineInputs, n: int, key_file: Path,
                 clock_us: Callable[[], int] = dbc.wall_clock_us) -> None:  # fmt: skip
        self.frames = request_frames(inputs, n)
        secoc = dbc.SecOC.from_file(key_file, clock_us)
        self.clock_us = secoc.clock_us
        self.tx = dbc.get_codec().transmitter(secoc)

    def __len__(self) -> int:
        return len(self.frames)

    @overload
    def __getitem__(self, k: int) -> Period: ...

    @overload
    def __getitem__(self, k: slice) -> Sequence[Period]: ...

    def __getitem__(self, k: int | slice) -> Period | Sequence[Period]:
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        vsr, ws = self.frames[k]
        now_us, encode = self.clock_us(), self.tx.encode
        return dbc.to_message(*encode(vsr, now_us)), dbc.to_message(*encode(ws, now_us))

    def start(self) -> can.Message:
        """BenchControl START (LOCKSTEP, as ``roundtrip.start_message``), authenticated now."""
        frame = dbc.BenchControl(dbc.BenchCommand.START, dbc.BenchMode.LOCKSTEP, 1, 0)
        return dbc.to_message(*self.tx.encode(frame))
