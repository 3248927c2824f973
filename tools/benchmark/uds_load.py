"""(g) Diagnostics beside control: the ECU's reaction time with and without a UDS tester.

The same driver and measurement as (c) (``roundtrip``), in rounds, with a tester process
beside ``abs-ecu`` on the same bus (``python -m tools.benchmark.uds_load``: udsoncan's
client over the kernel's ISO-TP socket where vcan0 has it, else can-isotp's user-space
stack): connected but idle, and reading DID 0x0110 (the live record, 10 bytes: a first
frame, a flow control and a consecutive frame) every 10 ms, in turn, the order reversed
every other round, so that both see the same stretch of the machine's load. The idle
tester keeps the rest equal: on the hub every client costs the hub a copy of every frame,
which slows every round trip whatever the ECU does. The tester runs at nice 19: a
workshop tester is another computer, and on a shared 2-core machine its own CPU time
would otherwise be taken from the ECU's process, which is not what this measures. The target: the ECU's
reaction p99 with the tester within 10 % of the p99 without it (``ecu.shell`` services
diagnostics only between control frames). The tester's own figures (reads, failures,
request-to-response times) come back in its last output line.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from tools.rig.transport import Transport

from . import ecu_reaction
from .inputs import OfflineInputs
from .roundtrip import WARMUP, RoundTrip, measure_peer, request_messages

POLL_S = 0.010
DID = 0x0110
P99_RATIO_MAX = 1.10


def poller_argv(python: str, interface: str, channel: str, idle: bool = False) -> list[str]:
    return [python, "-m", "tools.benchmark.uds_load", "--interface", interface, "--channel", channel,
            *(["--idle"] if idle else [])]  # fmt: skip


def measure(transport: Transport, inputs: OfflineInputs, frames: int, rounds: int, python: str, out: Path,
            log: Any = print) -> dict[str, Any]:  # fmt: skip
    """Rounds of (ECU alone, ECU with the tester); both merged, the tester's figures, the ratio."""
    i, ch = transport.interface, transport.channel
    ecu = ecu_reaction.argv(python, i, ch)
    rounds = max(1, min(rounds, frames))
    parts: dict[str, list[RoundTrip]] = {"alone": [], "polled": []}
    tester: list[dict[str, Any]] = []
    for r in range(rounds):
        n = frames // rounds + (r < frames % rounds)
        periods = request_messages(inputs, WARMUP + n)
        tag = f"-{r + 1}"
        order = (("alone", poller_argv(python, i, ch, idle=True)), ("polled", poller_argv(python, i, ch)))
        # Reversed every other round: a load drifting over the run favours neither.
        for name, beside in order if r % 2 == 0 else order[::-1]:
            log(f"bench: uds:{name} (round {r + 1}/{rounds}) ...")
            part = measure_peer("ecu", f"abs-ecu, {name}", ecu, transport, periods, out, tag=f"-{name}{tag}",
                                beside=beside)  # fmt: skip
            parts[name].append(part)
            if name == "polled":
                tester.append(_tester_result(out / f"ecu-{name}{tag}-beside.txt"))
    alone, polled = (RoundTrip.merge(parts[k]) for k in ("alone", "polled"))
    ratio = polled.stats.p99_us / alone.stats.p99_us if alone.stats.p99_us else None
    return {"alone": alone.to_dict(), "polled": polled.to_dict(), "tester": _pool(tester),
            "p99_ratio": ratio, "poll_s": POLL_S, "did": f"0x{DID:04X}"}  # fmt: skip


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
    """The tester: ReadDataByIdentifier every ``POLL_S`` until SIGTERM; a JSON line at the end."""
    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("--interface", required=True)
    p.add_argument("--channel", required=True)
    p.add_argument("--idle", action="store_true", help="connect, send nothing")
    args = p.parse_args(argv)
    import udsoncan  # only in the tester's process

    from tools.cli.uds import connect

    stop = False

    def on_term(signum: int, frame: Any) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_term)
    os.nice(19)
    reads, negative, failures, first_failure, latency_ms = 0, 0, 0, "", []
    with connect(args.interface, args.channel) as client:  # the kernel's ISO-TP where it has one
        print(f"uds tester: ready on {args.interface} {args.channel}", flush=True)
        t_next = time.monotonic()
        while not stop and args.idle:
            time.sleep(0.05)
        while not stop:
            t0 = time.monotonic()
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
