"""When a node obeys a BenchControl command: the rules, pure, shared by both nodes.

A command reaches these rules only once SecOC has authenticated it (``dbc.codec.Receiver``).
Then it is valid only in the state where it makes sense:

=========  ==========================  ==========================
state      START                       STOP / RESET
=========  ==========================  ==========================
IDLE       accepted: the timing mode   STOP accepted (ends the node);
           is set, once                RESET refused (nothing to reset)
RUNNING    refused: a running node's   accepted (RESET: the ECU starts a
           timing mode never changes   new stop; the plant ends its run)
=========  ==========================  ==========================

and a START whose mode differs from a mode the node was given at its start is refused.
Every command, obeyed or not, is logged with its reason (:class:`BenchLog`), and a node
ended by a STOP or RESET whose reason is not RUN_COMPLETE exits non-zero.
"""

from __future__ import annotations

import enum
from typing import Final

from .messages import BenchCommand, BenchControl, BenchMode, BenchReason


class NodeState(enum.Enum):
    IDLE = 0  # no START seen and nothing handled yet
    RUNNING = 1


class BenchVerdict(enum.Enum):
    START = 0
    STOP = 1
    RESET = 2
    REFUSED = 3


_START, _STOP, _RESET = BenchCommand.START, BenchCommand.STOP, BenchCommand.RESET
_RULES: Final = {
    (NodeState.IDLE, _START): BenchVerdict.START,
    (NodeState.IDLE, _STOP): BenchVerdict.STOP,
    (NodeState.RUNNING, _STOP): BenchVerdict.STOP,
    (NodeState.RUNNING, _RESET): BenchVerdict.RESET,
}


def bench_verdict(state: NodeState, cmd: BenchControl, fixed_mode: BenchMode | None) -> BenchVerdict:
    """What a node in ``state`` does with an authenticated command; ``fixed_mode``: the
    timing mode the node was started with, if any."""
    verdict = _RULES.get((state, cmd.bench_command), BenchVerdict.REFUSED)
    if verdict is BenchVerdict.START and fixed_mode is not None and cmd.bench_mode is not fixed_mode:
        return BenchVerdict.REFUSED
    return verdict


class BenchLog:
    """Every BenchControl a node received, with its verdict, and what ended the node."""

    __slots__ = ("entries", "ended_by")

    def __init__(self) -> None:
        self.entries: list[dict[str, object]] = []
        self.ended_by: dict[str, object] | None = None

    def add(self, cmd: BenchControl, verdict: BenchVerdict, t_s: float) -> dict[str, object]:
        entry: dict[str, object] = {"t_s": t_s, "command": cmd.bench_command.name, "mode": cmd.bench_mode.name,
                                    "seq": cmd.bench_cmd_seq, "reason": cmd.bench_reason.name,
                                    "verdict": verdict.name}  # fmt: skip
        self.entries.append(entry)
        return entry

    def end(self, entry: dict[str, object]) -> None:
        """The node ends because of the command logged as ``entry``."""
        if self.ended_by is None:
            self.ended_by = entry

    @property
    def refused(self) -> int:
        return sum(1 for e in self.entries if e["verdict"] == "REFUSED")

    def unexpected_end(self) -> bool:
        """Ended by a STOP or RESET that was not the bench's normal end of a run."""
        e = self.ended_by
        return e is not None and e["reason"] != BenchReason.RUN_COMPLETE.name

    def line(self) -> str:
        """One line for the node's output: what ended it, and why."""
        e = self.ended_by
        if e is None:
            return "not ended by BenchControl"
        return f"ended by BenchControl {e['command']} (reason {e['reason']}, seq {e['seq']})"
