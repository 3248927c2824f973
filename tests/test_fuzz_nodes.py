"""Fuzzing both nodes' receive paths with random frames (any ID, DLC 0-8, any payload):
no exception, and nothing is accepted that does not decode with a right CRC and counter."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dbc
from dbc import ERROR, EXTENDED, CanFrame
from ecu.bus_node import EcuNode
from ecu.config import ecu_config
from plant_emulator.bus_node import PlantNode
from plant_emulator.config import plant_config
from scenarios.reader import load

pytestmark = pytest.mark.faults
CODEC = dbc.get_codec()
OUR_IDS = [s.frame_id for s in CODEC.specs]
frames = st.builds(
    lambda i, ext, data, err: CanFrame(i, data, (EXTENDED if ext else 0) | (ERROR if err else 0)),
    st.one_of(st.sampled_from(OUR_IDS), st.integers(0, 0x7FF)),
    st.booleans(),
    st.binary(min_size=0, max_size=8),
    st.booleans(),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(frames, max_size=60))
def test_ecu_never_raises_and_answers_only_valid_wheel_speeds(received):
    node = EcuNode(ecu_config(load("paper-fig5")))
    rx = CODEC.receiver(accept=(dbc.WheelSpeed,))  # an independent judge of each frame
    valid_seqs, answered = set(), set()
    for k, f in enumerate(received):
        for out in node.receive(f, k * 1e-3).frames:
            g = CODEC.decode(out.arbitration_id, out.data)
            assert not isinstance(g, dbc.Rejected)  # what the ECU sends is always well formed
            if isinstance(g, dbc.BrakeCmd):
                answered.add(g.seq)
        if not f.flags & ERROR:
            r = rx.receive(f.arbitration_id, f.data, bool(f.flags & EXTENDED))
            if isinstance(r, dbc.WheelSpeed):
                valid_seqs.add(r.seq)
    assert answered <= valid_seqs


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(frames, max_size=60))
def test_plant_never_raises_and_takes_only_valid_brake_commands(received):
    node = PlantNode(plant_config(load("paper-fig5")), end_time_s=0.01, stop_speed_mps=0.5)
    rx = CODEC.receiver(accept=(dbc.BrakeCmd,))
    last_valid = None
    for f in received:
        node.receive(f)
        if not f.flags & ERROR:
            r = rx.receive(f.arbitration_id, f.data, bool(f.flags & EXTENDED))
            if isinstance(r, dbc.BrakeCmd):
                last_valid = r
    assert node.pending == last_valid
