"""(c) Our ECU's reaction time: the real ``abs-ecu`` process answering the driver's WheelSpeed.

Scenario paper-fig5 (full state feedback), so the driver's VehicleSpeedRef before each
WheelSpeed is used, not ignored. The ECU runs as in a real-time run (its wall-clock
WheelSpeed timeout on: the driver's closed loop keeps well inside it). Measured by
``roundtrip`` exactly as the floor and the naive echo are; in addition the capture is
checked with the bench's own analysis (``tools.analysis.capture_log``): every answer a valid
BrakeCmd (E2E CRC good), and its pairing giving the same reaction times.

Two variants, measured in the same rounds: unauthenticated (``--no-auth``: the driver's
frames are made ahead and carry no freshness) and with SecOC (``--key-file``: the driver
makes each period's frames as it sends them, ``secured.SecuredPeriods``). With SecOC the
check also runs every BrakeCmd of the capture through a receiver holding the key, its
clock set to the frame's capture time: each must pass the authenticator, the freshness
(newer than the last, not older than 1 s) and the E2E counter.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import can
import numpy as np

import dbc
from tools.analysis.capture_log import check_capture, pair_answers, read_capture

SCENARIO = "paper-fig5"


def argv(python: str, interface: str, channel: str, scenario: str = SCENARIO, key_file: Path | None = None) -> list[str]:
    """The command line of the ECU node (``abs-ecu``): with SecOC given ``key_file``, else
    ``--no-auth`` (the driver's frames made ahead carry no freshness)."""
    auth = ["--no-auth"] if key_file is None else ["--key-file", str(key_file)]
    return [python, "-m", "ecu.node", "--scenario", scenario, "--interface", interface, "--channel", channel, *auth]


def cross_check(capture: Path, reaction_us: np.ndarray, warmup: int, key_file: Path | None = None) -> list[str]:
    """Problems the bench's capture analysis finds in the ECU's capture (empty: none); with
    ``key_file``, also every BrakeCmd that a receiver holding the key refuses."""
    cap = read_capture(capture)
    notes = []
    report = check_capture(cap)
    bad = {m: r for m, r in report.rejections.items() if m == "BrakeCmd"}
    if bad:
        notes.append(f"BrakeCmd frames rejected by the codec: {bad['BrakeCmd']}")
    theirs = pair_answers(cap).reaction_us[warmup:]
    if len(theirs) != len(reaction_us) or not np.array_equal(theirs, reaction_us):
        notes.append(f"tools.analysis.capture_log.pair_answers disagrees: {len(theirs)} pairs against {len(reaction_us)}")
    if key_file is not None:
        answers, refused = authentic_answers(capture, key_file)
        if refused or not answers:
            detail = ", ".join(f"{k} {n}" for k, n in sorted(refused.items())) or "no BrakeCmd"
            notes.append(f"BrakeCmd frames refused by a receiver with the key: {detail} (of {answers})")
    return notes


def authentic_answers(capture: Path, key_file: Path) -> tuple[int, Counter[str]]:
    """(BrakeCmd frames in the capture, those a SecOC receiver refuses, by rejection kind)."""
    now_us = 0
    secoc = dbc.SecOC(dbc.load_key(key_file), lambda: now_us)
    rx = dbc.get_codec().receiver(accept=(dbc.BrakeCmd,), secoc=secoc)
    answer_id = dbc.frame_id(dbc.BrakeCmd)
    answers, refused = 0, Counter[str]()
    for msg in can.LogReader(str(capture)):
        if msg.arbitration_id != answer_id or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            continue
        now_us = int(round(msg.timestamp * 1e6))  # the receiver's clock: when the sniffer saw it
        answers += 1
        r = rx.receive_message(msg)
        if isinstance(r, dbc.Rejected):
            refused[r.reason.name] += 1
    return answers, refused
