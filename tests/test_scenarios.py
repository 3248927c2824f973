"""Scenario files: every built-in loads; bad files are refused with one line naming file, key and problem."""

import subprocess
import sys

import pytest

from ecu.config import ecu_config
from plant_emulator.config import plant_config
from scenarios.reader import ScenarioError, builtin_names, load

from .helpers import edited

BAD = {
    "unknown key": ({'r_w = "0.3 m"': 'r_w = "0.3 m"\nwheel_colour = "red"'}, "[vehicle] wheel_colour: unknown key"),
    "missing unit": ({'M_v = "1500 kg"': "M_v = 1500"}, "[vehicle] M_v: missing unit"),
    "negative mass": ({'M_v = "1500 kg"': 'M_v = "-1500 kg"'}, "[vehicle] M_v: must be > 0"),
    "NaN": ({'J_w = "1.0 kg m^2"': 'J_w = "nan kg m^2"'}, "[vehicle] J_w: not a finite number"),
    "wrong unit": ({'v0 = "25 m/s"': 'v0 = "25 m"'}, "[initial] v0: wrong unit 'm'"),
    "unknown section": ({"[tyre]": "[tire]"}, "[tire]: unknown section"),
    "bad toml": ({"[tyre]": "[tyre"}, "not valid TOML"),
}


def test_builtins_are_there():
    assert {"paper-fig5", "paper-fig6", "dry", "wet", "snow", "ice"} <= set(builtin_names())


@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_loads(name):
    doc = load(name)
    plant_config(doc)
    ecu_config(doc)


@pytest.mark.parametrize("case", list(BAD))
def test_bad_scenario_is_refused_naming_file_key_and_problem(tmp_path, case):
    replace, expected = BAD[case]
    path = edited(tmp_path, "paper-fig5", replace)
    with pytest.raises(ScenarioError) as err:
        doc = load(path)
        plant_config(doc)
        ecu_config(doc)
    msg = str(err.value)
    assert str(path) in msg and expected in msg and "\n" not in msg


@pytest.mark.parametrize("case", ["missing unit", "NaN"])
def test_cli_prints_one_line_and_no_traceback(tmp_path, case):
    path = edited(tmp_path, "paper-fig5", BAD[case][0])
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "sim", "--scenario", str(path), "--out", str(out)],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert str(path) in lines[0] and BAD[case][1] in lines[0]
    assert not out.exists()  # refused before anything was written


def test_unknown_builtin_name_lists_the_builtins():
    with pytest.raises(ScenarioError, match="paper-fig5"):
        load("no-such-scenario")
