"""``--set TABLE.KEY=VALUE`` (``scenarios.overrides``): values as a scenario file writes
them, checked like the file, with one-line errors naming the override."""

from __future__ import annotations

import pytest

from ecu.config import ecu_config
from plant_emulator.config import plant_config
from scenarios.overrides import apply_overrides, parse_override
from scenarios.reader import ScenarioError, load


def test_a_quantity_with_or_without_quotes_and_a_bare_value():
    assert parse_override('vehicle.M_v="1950 kg"').value == "1950 kg"
    assert parse_override("vehicle.M_v=1950 kg").value == "1950 kg"
    assert parse_override("observer.adapt=false").value is False
    assert parse_override("controller.phi=0.03").value == 0.03
    assert parse_override("ecu.actuator.tau=10 ms").path == ("ecu", "actuator", "tau")


def test_the_override_reaches_the_plant_and_leaves_the_file_alone():
    doc = load("dry")
    heavy = apply_overrides(doc, ["vehicle.M_v=1950 kg"])
    assert plant_config(heavy).vehicle.M_v == pytest.approx(1950.0)
    assert plant_config(load("dry")).vehicle.M_v == pytest.approx(1500.0)
    assert heavy.overrides == ("vehicle.M_v",) and doc.overrides == ()


def test_later_overrides_win():
    doc = apply_overrides(load("dry"), ["vehicle.M_v=1950 kg", "vehicle.M_v=1600 kg"])
    assert plant_config(doc).vehicle.M_v == pytest.approx(1600.0)


@pytest.mark.parametrize("text,words", [
    ("vehicle.M_v", "expected TABLE.KEY=VALUE"),
    ("M_v=1500 kg", "expected TABLE.KEY=VALUE"),
    ("vehicle.=1", "expected TABLE.KEY=VALUE"),
    ("nosuch.key=1", "no table [nosuch]"),
    ("faults.kind=drop", "no table [faults]"),
])  # fmt: skip
def test_malformed_overrides_are_one_line(text, words):
    with pytest.raises(ScenarioError) as e:
        parse_override(text)
    assert words in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("text,words", [
    ("vehicle.M_vv=1500 kg", "M_vv"),
    ("vehicle.M_v=-5 kg", "M_v"),
    ("vehicle.M_v=1500 furlongs", "M_v"),
    ("vehicle.M_v=nan kg", "M_v"),
])  # fmt: skip
def test_a_wrong_key_or_value_is_refused_as_in_a_file_and_names_the_override(text, words):
    doc = apply_overrides(load("dry"), [text])
    with pytest.raises(ScenarioError) as e:
        plant_config(doc)
        ecu_config(doc)
    msg = str(e.value)
    assert words in msg and "--set vehicle." in msg and "dry.toml" in msg and "\n" not in msg


def test_a_value_where_a_table_is_wanted_is_refused():
    with pytest.raises(ScenarioError, match="is a value, not a table"):
        apply_overrides(load("dry"), ["vehicle.M_v=1500 kg", "vehicle.M_v.x=1"])
