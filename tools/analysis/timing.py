"""Reaction time (WheelSpeed -> BrakeCmd) and cycle-time statistics of a capture.

The reaction time of a period is the receive time of its first ``BrakeCmd`` minus that of
its ``WheelSpeed``, both taken by the same sniffing socket (as candump takes them), so
the figure includes the ECU's computation and both frames' transmission, and no clock
offset between nodes. Percentiles are nearest-rank: each one is a reaction time that
occurred, never an interpolation between two.

The cycle-time check follows CANoe's: for every message with ``GenMsgCycleTime`` > 0,
the periods between consecutive frames of its identifier (decoded or not: a frame with a
bad CRC still took its slot), their mean, the jitter p99 = p99 of |period - nominal|,
and the gaps, periods longer than 1.5 nominal periods (a lost or late frame).

    cap = read_capture(path)
    report = latency_report(cap, load_database(), Thresholds(max_p99_us=500))
    report.broken   # ("--max-p99-us 500: reaction p99 612 us", ...) or ()
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from cantools.database.can import Database

from dbc import cycle_time_ms
from tools.analysis.capture_log import Capture, Pairing, PairingReport, pair_answers, pairing_report

GAP_FACTOR = 1.5  # a period longer than this many nominal periods is a gap
EARLY_FACTOR = 0.5  # one shorter than this is a burst (two frames in one slot)
QUANTILES = (("p50", 50.0), ("p90", 90.0), ("p99", 99.0), ("p99.9", 99.9))


def percentile(x: np.ndarray, q: float) -> float | None:
    """Nearest-rank percentile: the smallest sample with at least q % of samples <= it.

    The rank is ceil(q/100 * n) with a tolerance: in binary 99.9 % of 1000 is a hair
    above 999, and numpy's ``inverted_cdf`` then answers the 1000th sample.
    """
    n = len(x)
    if n == 0:
        return None
    rank = max(1, math.ceil(q / 100.0 * n - 1e-9))
    return float(np.partition(np.asarray(x), rank - 1)[rank - 1])


@dataclass(frozen=True)
class ReactionStats:
    """Reaction-time distribution of the answered periods [us]; None without any."""

    n: int
    p50_us: float | None
    p90_us: float | None
    p99_us: float | None
    p999_us: float | None
    max_us: float | None
    mean_us: float | None

    @classmethod
    def of(cls, reaction_us: np.ndarray) -> ReactionStats:
        qs = {name: percentile(reaction_us, q) for name, q in QUANTILES}
        if len(reaction_us) == 0:
            return cls(0, None, None, None, None, None, None)
        return cls(len(reaction_us), qs["p50"], qs["p90"], qs["p99"], qs["p99.9"],
                   float(reaction_us.max()), float(reaction_us.mean()))  # fmt: skip


@dataclass(frozen=True)
class CycleStats:
    """Timing of one periodic message against its GenMsgCycleTime [us]."""

    message: str
    nominal_us: float
    frames: int
    mean_period_us: float | None
    jitter_p99_us: float | None  # p99 of |period - nominal|
    jitter_max_us: float | None
    max_period_us: float | None
    gaps: int  # periods > GAP_FACTOR * nominal
    early: int  # periods < EARLY_FACTOR * nominal


@dataclass(frozen=True)
class Thresholds:
    """Limits from the command line; None means not checked."""

    max_p99_us: float | None = None
    max_p999_us: float | None = None
    max_unanswered: int | None = None
    max_jitter_p99_us: float | None = None  # for every periodic message
    max_gaps: int | None = None  # for every periodic message


@dataclass(frozen=True)
class LatencyReport:
    """Everything ``abs-bench latency`` reports; ``broken`` names each threshold broken."""

    path: str | None
    frames: int
    duration_s: float
    reaction: ReactionStats
    pairing: PairingReport
    cycles: dict[str, CycleStats]
    thresholds: Thresholds = field(default_factory=Thresholds)
    broken: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.broken

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "ok": self.ok}


def reaction_times(cap: Capture) -> np.ndarray:
    """Reaction time of every answered WheelSpeed period [us], in capture order."""
    return pair_answers(cap).reaction_us


def message_cycle_stats(t_us: np.ndarray, nominal_us: float, message: str = "") -> CycleStats:
    """Cycle statistics of one train of receive times [us] against a nominal period."""
    period = np.diff(t_us).astype(np.float64)
    if len(period) == 0:
        return CycleStats(message, nominal_us, len(t_us), None, None, None, None, 0, 0)
    dev = np.abs(period - nominal_us)
    return CycleStats(
        message=message,
        nominal_us=nominal_us,
        frames=len(t_us),
        mean_period_us=float(period.mean()),
        jitter_p99_us=percentile(dev, 99.0),
        jitter_max_us=float(dev.max()),
        max_period_us=float(period.max()),
        gaps=int(np.count_nonzero(period > GAP_FACTOR * nominal_us)),
        early=int(np.count_nonzero(period < EARLY_FACTOR * nominal_us)),
    )


def cycle_stats(cap: Capture, db: Database) -> dict[str, CycleStats]:
    """Cycle statistics of every message of ``db`` with a GenMsgCycleTime > 0."""
    out = {}
    for message in db.messages:
        nominal_ms = cycle_time_ms(message)
        if nominal_ms > 0:
            t = cap.t_us[cap.indices(message.name)]
            out[message.name] = message_cycle_stats(t, nominal_ms * 1000.0, message.name)
    return out


def broken_thresholds(
    reaction: ReactionStats, pairing: PairingReport, cycles: dict[str, CycleStats], th: Thresholds
) -> tuple[str, ...]:
    """One line per threshold broken, starting with its command-line option."""
    broken = []
    for option, limit, value, what in (
        ("--max-p99-us", th.max_p99_us, reaction.p99_us, "reaction p99"),
        ("--max-p999-us", th.max_p999_us, reaction.p999_us, "reaction p99.9"),
    ):
        if limit is None:
            continue
        if value is None:
            broken.append(f"{option} {limit:g}: no WheelSpeed -> BrakeCmd pairs to measure")
        elif value > limit:
            broken.append(f"{option} {limit:g}: {what} {value:.0f} us")
    if th.max_unanswered is not None and pairing.unanswered > th.max_unanswered:
        broken.append(f"--max-unanswered {th.max_unanswered}: {pairing.unanswered} WheelSpeed unanswered")
    for c in cycles.values():
        if th.max_jitter_p99_us is not None and c.jitter_p99_us is not None and c.jitter_p99_us > th.max_jitter_p99_us:
            broken.append(f"--max-jitter-p99-us {th.max_jitter_p99_us:g}: {c.message} jitter p99 {c.jitter_p99_us:.0f} us")
        if th.max_gaps is not None and c.frames == 0:  # a cyclic message never sent: one long gap
            broken.append(f"--max-gaps {th.max_gaps}: {c.message} not in the capture")
        elif th.max_gaps is not None and c.gaps > th.max_gaps:
            broken.append(f"--max-gaps {th.max_gaps}: {c.message} {c.gaps} gaps")
    return tuple(broken)


def latency_report(
    cap: Capture, db: Database, thresholds: Thresholds | None = None, pairing: Pairing | None = None
) -> LatencyReport:
    """Reaction times, pairing counts and cycle statistics of a capture, checked against
    ``thresholds``. Pure: no files (see :func:`write_outputs`). ``pairing``: a
    :func:`pair_answers` of ``cap`` already computed."""
    thresholds = thresholds or Thresholds()
    pairing = pairing or pair_answers(cap)
    reaction = ReactionStats.of(pairing.reaction_us)
    pairs = pairing_report(cap, pairing)
    cycles = cycle_stats(cap, db)
    return LatencyReport(
        path=None if cap.path is None else str(cap.path),
        frames=len(cap),
        duration_s=cap.duration_s,
        reaction=reaction,
        pairing=pairs,
        cycles=cycles,
        thresholds=thresholds,
        broken=broken_thresholds(reaction, pairs, cycles, thresholds),
    )


def write_histogram(reaction_us: np.ndarray, path: Path, title: str = "") -> Path:
    """Histogram of reaction times as a PNG, log count axis (the tail is what matters)."""
    import matplotlib

    matplotlib.use("Agg")  # files only: these machines have no screen
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    if len(reaction_us):
        ax.hist(reaction_us, bins=min(200, max(10, int(np.sqrt(len(reaction_us))))), color="C0")
        ax.set_yscale("log")
        for (name, q), style in zip(QUANTILES, (":", "--", "-.", "-")):
            v = percentile(reaction_us, q)
            ax.axvline(v, color="C3", linestyle=style, label=f"{name} {v:.0f} us")
        ax.legend()
    else:
        ax.text(0.5, 0.5, "no WheelSpeed -> BrakeCmd pairs", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("reaction time WheelSpeed -> BrakeCmd [us]")
    ax.set_ylabel("periods")
    ax.set_title(title or f"reaction time, {len(reaction_us)} periods")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(report: LatencyReport, reaction_us: np.ndarray, out_dir: Path) -> tuple[Path, Path]:
    """Write ``latency.json`` and ``latency_hist.png`` into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / "latency.json"
    json_path.write_text(json.dumps(report.to_dict(), indent=2) + "\n")
    png = write_histogram(reaction_us, out_dir / "latency_hist.png", f"{Path(report.path or '').name} reaction time")
    return json_path, png


def _us(x: float | None, spec: str = ".0f") -> str:
    return "-" if x is None else format(x, spec)


def format_table(report: LatencyReport) -> str:
    """The report as a compact terminal table."""
    r, p = report.reaction, report.pairing
    lines = [
        f"{report.path or 'capture'}: {report.frames} frames over {report.duration_s:.3f} s",
        f"reaction WheelSpeed -> BrakeCmd [us] ({r.n} periods): p50 {_us(r.p50_us)}  p90 {_us(r.p90_us)}  "
        f"p99 {_us(r.p99_us)}  p99.9 {_us(r.p999_us)}  max {_us(r.max_us)}",
        f"unanswered {p.unanswered} (+{p.unanswered_at_end} at the end), duplicate answers "
        f"{p.duplicate_answers}, answers to an unknown seq {p.unknown_answers}",
        "",
        f"{'message':<16}{'cycle':>8}{'frames':>9}{'mean period':>13}{'jitter p99':>12}{'max period':>12}{'gaps':>6}",
    ]
    for c in report.cycles.values():
        lines.append(f"{c.message:<16}{c.nominal_us / 1000:>6g}ms{c.frames:>9}{_us(c.mean_period_us, '.1f'):>10} us"
                     f"{_us(c.jitter_p99_us):>9} us{_us(c.max_period_us):>9} us{c.gaps:>6}")  # fmt: skip
    if report.broken:
        lines.append("")
        lines.extend(f"BROKEN {b}" for b in report.broken)
    return "\n".join(lines)
