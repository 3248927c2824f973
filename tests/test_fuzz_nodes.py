"""Fuzzing both nodes' receive paths with random frames (any ID, DLC 0-8, any payload):
no exception, and nothing is accepted that does not decode with a right CRC and counter."""

from __future__ import annotations

import itertools

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dbc
from ecu.config import ecu_config
from ecu.node import EcuNode
from plant_emulator.config import plant_config
from plant_emulator.node import PlantNode
from scenarios.reader import load

pytestmark = pytest.mark.faults
CODEC = dbc.get_codec()
OUR_IDS = [s.frame_id for s in CODEC.specs]
_ch = itertools.count()

frames = st.builds(
    lambda i, ext, data, err: can.Message(arbitration_id=i, is_extended_id=ext, data=data, is_error_frame=err),
    st.one_of(st.sampled_from(OUR_IDS), st.integers(0, 0x7FF)),
    st.booleans(),
    st.binary(min_size=0, max_size=8),
    st.booleans(),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(frames, max_size=60))
def test_ecu_never_raises_and_answers_only_valid_wheel_speeds(msgs):
    ch = f"fuzz-ecu-{next(_ch)}"
    bus, sniff = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    try:
        node = EcuNode(ecu_config(load("paper-fig5")), bus)
        rx = CODEC.receiver(accept=(dbc.WheelSpeed,))  # an independent judge of each frame
        valid_seqs = set()
        for m in msgs:
            node.handle(m)
            if not m.is_error_frame:
                r = rx.receive_message(m)
                if isinstance(r, dbc.WheelSpeed):
                    valid_seqs.add(r.seq)
        answered = set()
        while (out := sniff.recv(0)) is not None:
            f = CODEC.decode(out.arbitration_id, out.data)
            assert not isinstance(f, dbc.Rejected)  # what the ECU sends is always well formed
            if isinstance(f, dbc.BrakeCmd):
                answered.add(f.seq)
        assert answered <= valid_seqs
    finally:
        bus.shutdown()
        sniff.shutdown()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(frames, max_size=60))
def test_plant_never_raises_and_takes_only_valid_brake_commands(msgs):
    ch = f"fuzz-plant-{next(_ch)}"
    bus = can.Bus(interface="virtual", channel=ch)
    try:
        node = PlantNode(plant_config(load("paper-fig5")), bus, end_time_s=0.01, stop_speed_mps=0.5)
        rx = CODEC.receiver(accept=(dbc.BrakeCmd,))
        last_valid = None
        for m in msgs:
            node._handle(m)
            if not m.is_error_frame:
                r = rx.receive_message(m)
                if isinstance(r, dbc.BrakeCmd):
                    last_valid = r
        assert node._pending == last_valid
    finally:
        bus.shutdown()
