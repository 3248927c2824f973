"""(c) Our ECU's reaction time: the real ``abs-ecu`` process answering the driver's WheelSpeed.

Scenario paper-fig5 (full state feedback), so the driver's VehicleSpeedRef before each
WheelSpeed is used, not ignored. The ECU runs as in a real-time run (its wall-clock
WheelSpeed timeout on: the driver's closed loop keeps well inside it). Measured by
``roundtrip`` exactly as the floor and the naive echo are; in addition the capture is
checked with the bench's own analysis (``tools.analysis.capture_log``): every answer a valid
BrakeCmd (E2E CRC good), and its pairing giving the same reaction times.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tools.analysis.capture_log import check_capture, pair_answers, read_capture

SCENARIO = "paper-fig5"


def argv(python: str, interface: str, channel: str, scenario: str = SCENARIO) -> list[str]:
    """The command line of the ECU node (``abs-ecu``)."""
    # Unauthenticated: the driver's frames are made ahead of the run, so a freshness value
    # (their send time) cannot be in them; the cost of SecOC itself is not in this figure.
    return [python, "-m", "ecu.node", "--scenario", scenario, "--interface", interface, "--channel", channel, "--no-auth"]


def cross_check(capture: Path, reaction_us: np.ndarray, warmup: int) -> list[str]:
    """Problems the bench's capture analysis finds in the ECU's capture (empty: none)."""
    cap = read_capture(capture)
    notes = []
    report = check_capture(cap)
    bad = {m: r for m, r in report.rejections.items() if m == "BrakeCmd"}
    if bad:
        notes.append(f"BrakeCmd frames rejected by the codec: {bad['BrakeCmd']}")
    theirs = pair_answers(cap).reaction_us[warmup:]
    if len(theirs) != len(reaction_us) or not np.array_equal(theirs, reaction_us):
        notes.append(f"tools.analysis.capture_log.pair_answers disagrees: {len(theirs)} pairs against {len(reaction_us)}")
    return notes
