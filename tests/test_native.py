"""The mypyc build (``make native``, ``dbc/native.py``): used only while fresh, and the same
results as the plain-Python sources.

CI (``ABS_BENCH_REQUIRE_NATIVE=1``, set by ``.ci/run``) also requires that this suite ran
on the compiled modules; elsewhere a missing build is no failure, the bench runs as Python.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from dbc import native
from dbc.native import MODULES
from scenarios.reader import load
from tools.sim.lockstep import run_lockstep

REQUIRE_ENV = "ABS_BENCH_REQUIRE_NATIVE"

def test_the_build_is_in_use_when_required():
    if os.environ.get(REQUIRE_ENV) != "1":
        pytest.skip(f"{REQUIRE_ENV} is not set: the build is optional here ({native.status()[1]})")
    if os.environ.get(native.PURE_ENV, "") not in ("", "0"):
        pytest.skip(f"{native.PURE_ENV} is set: this run checks the plain sources")
    assert native.compiled(), native.status()[1]
    import ecu.shell
    import plant_emulator.plant

    for module in (ecu.shell, plant_emulator.plant):
        assert module.__file__ is not None and module.__file__.startswith(str(native.BUILD_DIR)), module.__file__

def test_an_edited_source_makes_the_build_stale():
    digests = {rel: native.source_digest(native.ROOT / rel) for rel in MODULES}
    good = {"tag": native.build_tag(), "sources": digests}
    assert native.stale_reason(good) is None
    edited = dict(digests, **{MODULES[0]: "0" * 64})
    assert native.stale_reason({**good, "sources": edited}) == f"stale: {MODULES[0]} changed since the build (make native)"
    assert "built for" in (native.stale_reason({**good, "tag": "cpython-27-amiga"}) or "")

def test_without_a_fresh_build_the_package_path_is_unchanged(monkeypatch):
    monkeypatch.setattr(native, "compiled", lambda: False)
    assert native.use_compiled("ecu", ["/x/ecu"]) == ["/x/ecu"]

def test_compiled_and_plain_python_give_the_same_lockstep_trace():
    """The in-process lockstep of paper-fig6 (tone wheel, b2N change, icy patch) here and in a
    fresh interpreter with ABS_BENCH_PURE=1: every column equal to the last bit."""
    doc = load("paper-fig6")
    here = run_lockstep(doc, max_periods=600).trace()
    code = ("import json, sys; from scenarios.reader import load; from tools.sim.lockstep import run_lockstep; "
            "from dbc import native; t = run_lockstep(load('paper-fig6'), max_periods=600).trace(); "
            "print(json.dumps({'status': native.status()[1], 'trace': {k: v.tolist() for k, v in t.items()}}))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env={**os.environ, native.PURE_ENV: "1"}, check=True)  # fmt: skip
    other = json.loads(done.stdout)
    assert other["status"].startswith("off")
    assert set(other["trace"]) == set(here)
    for column, values in here.items():
        np.testing.assert_array_equal(np.asarray(other["trace"][column], dtype=float), values, err_msg=column)
