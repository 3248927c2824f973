"""(g) Diagnostics beside control: the ECU's reaction time with and without a UDS tester.

The same driver and measurement as (c) (``roundtrip``), with a tester process beside
``abs-ecu`` on the same bus (``python -m tools.benchmark.uds_load``: udsoncan's client over
the kernel's ISO-TP socket where vcan0 has it, else can-isotp's user-space stack) that
alternates ``PHASE_S`` of reading DID 0x0110 (the live record, 10 bytes: a first frame, a
flow control and a consecutive frame) every 10 ms with ``PHASE_S`` of silence. Each answered
WheelSpeed is then classed by the capture: polled when a UDS frame (request or response)
lies within ``2 POLL_S`` of it, idle when none lies within ``5 POLL_S``; the few at a
phase's edge are left out. Both classes come from the same ECU process, driver, sniffer and
stretch of time, interleaved a quarter second at a time, so a load that drifts over the run
or differs between process starts (inside the TCG guest by up to 2x between boots) moves
both alike; two separate runs, one idle and one polled, measured mostly that. The tester
runs under SCHED_IDLE (else nice 19): a workshop tester is another computer, and on a
shared 2-core machine its own CPU time would otherwise be taken from the ECU's process,
which is not what this measures. The target: the ECU's reaction p99 in the polled phases
within 10 % of the p99 in the idle ones (``abs-ecu`` serves UDS in its diagnostic task,
``ecu.diag_task``, a process its control loop preempts). The tester's own figures (reads,
failures, request-to-response times) come back in its last output line.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

import dbc
from tools.analysis.capture_log import read_capture
from tools.analysis.timing import ReactionStats
from tools.rig.transport import Transport

from . import ecu_reaction
from .inputs import OfflineInputs
from .roundtrip import WARMUP, RoundTrip, measure_peer, pair_by_seq, request_messages, seq_of_columns

POLL_S = 0.010
PHASE_S = 0.25  # the tester's polling and silent phases
DID = 0x0110
P99_RATIO_MAX = 1.10
UDS_IDS = (dbc.frame_id(dbc.UdsRequest), dbc.frame_id(dbc.UdsResponse))


def poller_argv(python: str, interface: str, channel: str, idle: bool = False) -> list[str]:
    return [python, "-m", "tools.benchmark.uds_load", "--interface", interface, "--channel", channel,
            *(["--idle"] if idle else [])]  # fmt: skip


def classify(capture: Path, warmup: int) -> tuple[np.ndarray, np.ndarray]:
    """The reaction times [us] of the answered WheelSpeeds in the capture, split into those
    near the tester's traffic (polled) and those far from it (idle); see the module doc."""
    cap = read_capture(capture)
    pairs = pair_by_seq(cap.t_us, cap.arbitration_id, seq_of_columns(cap.data), skip=warmup)
    uds_t = np.sort(cap.t_us[np.isin(cap.arbitration_id, UDS_IDS)])
    t = pairs.request_t_us
    if len(uds_t) == 0:
        return np.empty(0), pairs.reaction_us
    j, last = np.searchsorted(uds_t, t), len(uds_t) - 1
    nearest = np.minimum(np.abs(t - uds_t[np.clip(j - 1, 0, last)]), np.abs(uds_t[np.clip(j, 0, last)] - t))
    return pairs.reaction_us[nearest <= 2 * POLL_S * 1e6], pairs.reaction_us[nearest >= 5 * POLL_S * 1e6]


def _part(what: str, reaction_us: np.ndarray, unanswered: int) -> dict[str, Any]:
    return {"what": what, "stats": asdict(ReactionStats.of(reaction_us)), "unanswered": unanswered}


def measure(transport: Transport, inputs: OfflineInputs, frames: int, rounds: int, python: str, out: Path,
            log: Any = print) -> dict[str, Any]:  # fmt: skip
    """Rounds of the ECU with the phased tester beside it; the idle and polled classes, the tester's figures, the ratio."""
    i, ch = transport.interface, transport.channel
    ecu = ecu_reaction.argv(python, i, ch)
    rounds = max(1, min(rounds, frames))
    parts: list[RoundTrip] = []
    polled, idle, tester = [], [], []
    for r in range(rounds):
        n = frames // rounds + (r < frames % rounds)
        log(f"bench: uds (round {r + 1}/{rounds}) ...")
        part = measure_peer("ecu", "abs-ecu beside a UDS tester", ecu, transport, request_messages(inputs, WARMUP + n),
                            out, tag=f"-uds-{r + 1}", beside=poller_argv(python, i, ch))  # fmt: skip
        parts.append(part)
        p, q = classify(Path(part.captures[0]), WARMUP)
        polled.append(p)
        idle.append(q)
        tester.append(_tester_result(out / f"ecu-uds-{r + 1}-beside.txt"))
    pooled, quiet = np.concatenate(polled), np.concatenate(idle)
    merged = RoundTrip.merge(parts)
    a, b = ReactionStats.of(quiet).p99_us, ReactionStats.of(pooled).p99_us
    return {"alone": _part("tester silent (its idle phases)", quiet, merged.unanswered),
            "polled": _part(f"tester reading DID 0x{DID:04X} every {POLL_S * 1e3:g} ms", pooled, merged.unanswered),
            "all": merged.to_dict(), "tester": _pool(tester), "p99_ratio": b / a if a and b else None,
            "poll_s": POLL_S, "phase_s": PHASE_S, "did": f"0x{DID:04X}"}  # fmt: skip


def _tester_result(path: Path) -> dict[str, Any]:
    lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"the UDS tester wrote no result: {path}")
    return dict(json.loads(lines[-1]))


def _pool(results: list[dict[str, Any]]) -> dict[str, Any]:
    lat = np.concatenate([np.asarray(r["latency_ms"], dtype=np.float64) for r in results]) if results else np.empty(0)
    return {"reads": int(sum(r["reads"] for r in results)), "negative": int(sum(r["negative"] for r in results)),
            "failures": int(sum(r["failures"] for r in results)),
            "latency_p50_ms": float(np.percentile(lat, 50)) if len(lat) else None,
            "latency_p99_ms": float(np.percentile(lat, 99)) if len(lat) else None,
            "first_failure": next((r["first_failure"] for r in results if r["first_failure"]), "")}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """The tester: ReadDataByIdentifier every ``POLL_S`` in every other ``PHASE_S`` until SIGTERM; a JSON line at the end."""
    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("--interface", required=True)
    p.add_argument("--channel", required=True)
    p.add_argument("--idle", action="store_true", help="connect, send nothing")
    args = p.parse_args(argv)
    import udsoncan  # only in the tester's process

    from ecu.diag_task import lowest_priority
    from tools.cli.uds import connect

    stop = False

    def on_term(signum: int, frame: Any) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_term)
    lowest_priority()  # another computer (see the module doc)
    reads, negative, failures, first_failure, latency_ms = 0, 0, 0, "", []
    with connect(args.interface, args.channel) as client:  # the kernel's ISO-TP where it has one
        print(f"uds tester: ready on {args.interface} {args.channel}", flush=True)
        t_next = phase_end = time.monotonic()
        polling = False
        while not stop and args.idle:
            time.sleep(0.05)
        while not stop:
            t0 = time.monotonic()
            if t0 >= phase_end:  # polling and silence in turn (see the module doc)
                polling, phase_end = not polling, t0 + PHASE_S
            if not polling:
                time.sleep(min(POLL_S, max(0.0, phase_end - t0)))
                t_next = time.monotonic()
                continue
            try:
                client.read_data_by_identifier(DID)
                reads += 1
                latency_ms.append((time.monotonic() - t0) * 1e3)
            except udsoncan.exceptions.NegativeResponseException:
                negative += 1  # conditionsNotCorrect until the ECU has computed its first period
            except Exception as exc:  # noqa: BLE001 - counted and named, the polling goes on
                failures += 1
                first_failure = first_failure or f"{type(exc).__name__}: {exc}"
            t_next += POLL_S
            time.sleep(max(0.0, t_next - time.monotonic()))
    print(json.dumps({"reads": reads, "negative": negative, "failures": failures, "first_failure": first_failure,
                      "latency_ms": [round(x, 3) for x in latency_ms]}), flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
