"""(f) CPU time of one ECU step (observer + controller + modes: ``EcuCore.step``), in process.

The inputs are an offline run's (``inputs.offline_inputs``), replayed in order from the same
initial state, so every call sees the state the real run had at that period (the replay is
checked to reproduce the run's torque requests). Each call is timed alone with
``time.perf_counter_ns``; the cost of one pair of clock reads, measured the same way on an
empty call, is subtracted. The run is replayed until at least ``min_calls`` steps are timed.
Garbage collection stays on, as in the node.

Wall time per call counts the moments the OS ran something else: on a shared machine a few
calls in ten thousand take milliseconds, enough to move the mean. So the CPU time of the
whole replay (``time.process_time_ns``, which stops while the process is not running), less
the clock reads, over the calls, is reported beside it as ``cpu_mean_us``: the figure the
step target is checked against.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ecu.config import ecu_config
from scenarios.reader import load
from tools.analysis.timing import percentile
from tools.sim.offline import bus_quantiser

from .inputs import OfflineInputs, offline_inputs

# One scenario per feedback, each set up for it: the default sliding observer (Fig. 8),
# full state feedback (Fig. 5) and the EKF (Fig. 7).
FEEDBACK_SCENARIOS = (("sliding", "paper-fig8"), ("state", "paper-fig5"), ("ekf", "paper-fig7"))


@dataclass(frozen=True)
class StepCost:
    """Per-call CPU time of ``EcuCore.step`` for one feedback [us]."""

    feedback: str
    scenario: str
    calls: int
    mean_us: float
    p50_us: float
    p99_us: float
    max_us: float
    cpu_mean_us: float  # process CPU time over the calls (the OS's interruptions left out)
    clock_overhead_us: float  # subtracted from every call
    replay_matches: bool  # the replay gave the offline run's torque requests

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def clock_overhead_ns(n: int = 20000) -> float:
    """Median cost of two ``perf_counter_ns`` reads around an empty call [ns]."""
    clock = time.perf_counter_ns

    def empty() -> None:
        return None

    samples = np.empty(n, dtype=np.int64)
    for i in range(n):
        t0 = clock()
        empty()
        samples[i] = clock() - t0
    return float(np.median(samples))


def time_steps(inputs: OfflineInputs, feedback: str, scenario: str, min_calls: int = 20000) -> StepCost:
    """Replay ``inputs`` through a fresh core of the scenario's ECU, timing every step."""
    cfg = ecu_config(load(scenario))
    core = cfg.core
    inps = inputs.ecu_inputs()
    clock = time.perf_counter_ns
    overhead = clock_overhead_ns()
    passes = max(1, math.ceil(min_calls / max(1, len(inps))))
    samples = np.empty(passes * len(inps), dtype=np.int64)
    torque = np.empty(len(inps))
    i = 0
    step = core.step
    cpu0 = time.process_time_ns()
    for _ in range(passes):
        st = cfg.initial_state(inputs.y0_radps)
        for k, inp in enumerate(inps):
            t0 = clock()
            st, out = step(st, inp)
            samples[i] = clock() - t0
            torque[k] = out.brake_torque_nm
            i += 1
    cpu_ns = time.process_time_ns() - cpu0 - overhead * len(samples)
    q = bus_quantiser()
    replayed = np.array([q("torque_request", t) for t in torque])
    matches = bool(np.allclose(replayed, inputs.run.columns["brake_torque_cmd_nm"], atol=1e-9, rtol=0))
    us = np.maximum(samples - overhead, 0) / 1e3
    return StepCost(feedback, scenario, len(us), float(us.mean()), percentile(us, 50.0), percentile(us, 99.0),
                    float(us.max()), max(cpu_ns, 0) / len(samples) / 1e3, overhead / 1e3, matches)  # fmt: skip


def measure(min_calls: int = 20000) -> dict[str, StepCost]:
    """Step cost of every feedback, each on its own scenario's offline inputs."""
    out = {}
    for feedback, scenario in FEEDBACK_SCENARIOS:
        out[feedback] = time_steps(offline_inputs(load(scenario)), feedback, scenario, min_calls)
    return out
