"""The mypyc build (``setup.py``, ``tools/native.py``): the check says what is compiled and
when it is stale, a compiled install works from site-packages, and compiled and plain Python
give the same results.

CI (``ABS_BENCH_REQUIRE_NATIVE=1``, set by ``.ci/run``) also requires that this suite ran
on the compiled modules; elsewhere a missing build is a skip, the bench runs as Python.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from scenarios.reader import load
from tools import native
from tools.sim.lockstep import run_lockstep

ROOT = Path(__file__).resolve().parents[1]
SUFFIX = native.EXT_SUFFIXES[0]
# A short in-process lockstep run: what an installed build must be able to do. The module
# paths in it may move; they are written here only.
LOCKSTEP_SNIPPET = ("from tools.sim.lockstep import run_lockstep; from scenarios.reader import load; "
                    "LOCKSTEP = run_lockstep(load('paper-fig5'), max_periods=50)")  # fmt: skip


def _pure() -> bool:
    return os.environ.get(native.PURE_ENV, "") not in ("", "0")


def _need_build() -> None:
    """Skip, saying why, where this process has no compiled modules; fail instead under REQUIRE."""
    if _pure():
        pytest.skip(f"{native.PURE_ENV}=1: this is the plain-Python pass")
    if not native.compiled():
        why = f"no mypyc build here ({native.status()[1]})"
        if os.environ.get(native.REQUIRE_ENV) == "1":
            pytest.fail(f"{native.REQUIRE_ENV}=1 but {why}", pytrace=False)
        pytest.skip(why)


# -- the check, on a build made up in tmp_path ------------------------------------------

MODS = ("pkg/a.py", "pkg/b.py")


def fake_build(root: Path, compiled: tuple[str, ...] = MODS) -> tuple[Path, object]:
    """Sources of MODS under root, (empty) extension files for ``compiled``, and their manifest."""
    (root / "pkg").mkdir(parents=True, exist_ok=True)
    for rel in MODS:
        (root / rel).write_text(f"X = {rel!r}\n")
    for rel in compiled:
        (root / rel).with_suffix(SUFFIX).write_bytes(b"")
    manifest = root / native.MANIFEST_NAME
    manifest.write_text(json.dumps(native.make_manifest(root, "0.0", MODS)))

    def find(name: str) -> str:
        base = root / name.replace(".", "/")
        ext = base.with_suffix(SUFFIX)
        return str(ext if ext.exists() else base.with_suffix(".py"))

    return manifest, find


def test_a_fresh_build_has_no_problem(tmp_path):
    manifest, find = fake_build(tmp_path)
    mods = native.survey(MODS, manifest, find=find)
    assert [m.compiled for m in mods] == [True, True] and all(m.stale is None for m in mods)
    assert native.verdict(mods, {native.REQUIRE_ENV: "1"}, manifest) == (None, False)


def test_an_edited_source_is_reported_stale_by_the_cheap_check(tmp_path):
    manifest, find = fake_build(tmp_path)
    src = tmp_path / "pkg/b.py"
    before = src.stat()
    src.write_text(src.read_text().replace("b", "c"))  # the same size: only the hash tells
    os.utime(src, ns=(before.st_atime_ns, before.st_mtime_ns + 10**9))
    mods = native.survey(MODS, manifest, find=find)
    assert mods[1].stale == "pkg/b.py changed since the build"
    line, fatal = native.verdict(mods, {}, manifest)
    assert line == ("the mypyc build is stale: pkg/b.py changed since the build (the compiled module runs the "
                    "old code): make native") and not fatal  # fmt: skip
    assert native.verdict(mods, {native.REQUIRE_ENV: "1"}, manifest)[1]  # an error where required


def test_a_touched_but_unchanged_source_is_fresh(tmp_path):
    manifest, find = fake_build(tmp_path)
    os.utime(tmp_path / "pkg/a.py", ns=(0, 10**9))
    assert all(m.stale is None for m in native.survey(MODS, manifest, find=find))


def test_the_start_up_check_prints_one_line_and_fails_only_where_required(tmp_path, monkeypatch, capsys):
    manifest, find = fake_build(tmp_path)
    (tmp_path / "pkg/a.py").write_text("X = 'a much longer source than it was'\n")
    monkeypatch.setattr(native, "MANIFEST", manifest)
    monkeypatch.setattr(native, "locate", find)
    monkeypatch.setattr(native, "MODULES", MODS)
    monkeypatch.delenv(native.REQUIRE_ENV, raising=False)
    monkeypatch.delenv(native.PURE_ENV, raising=False)
    assert native.check("abs-bench") is None
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("abs-bench: warning: the mypyc build is stale: pkg/a.py")
    assert "make native" in err
    monkeypatch.setenv(native.REQUIRE_ENV, "1")
    assert native.check("abs-bench") == 1
    assert capsys.readouterr().err.startswith("abs-bench: error: the mypyc build is stale")


def test_a_partial_or_foreign_build_is_stale(tmp_path):
    manifest, find = fake_build(tmp_path, compiled=("pkg/a.py",))
    found = native.problems(native.survey(MODS, manifest, find=find), manifest)
    assert found == ["pkg/b.py is not compiled, though 1 of MODULES are (the build predates MODULES)"]
    doc = json.loads(manifest.read_text())
    manifest.write_text(json.dumps({**doc, "interpreter": ".cpython-27-amiga.so"}))
    (tmp_path / "pkg/a.py").with_suffix(SUFFIX).unlink()
    found = native.problems(native.survey(MODS, manifest, find=find), manifest)
    assert len(found) == 1 and "it is for .cpython-27-amiga.so" in found[0]


def test_a_missing_build_is_an_error_only_where_required(tmp_path):
    manifest, find = fake_build(tmp_path, compiled=())
    manifest.unlink()
    mods = native.survey(MODS, manifest, find=find)
    assert native.verdict(mods, {}, manifest) == (None, False)  # plain Python, as asked for
    line, fatal = native.verdict(mods, {native.REQUIRE_ENV: "1"}, manifest)
    assert fatal and line is not None and "not compiled" in line and "make native" in line


def test_a_compiled_module_is_an_error_where_plain_python_is_asked_for(tmp_path):
    manifest, find = fake_build(tmp_path)
    line, fatal = native.verdict(native.survey(MODS, manifest, find=find), {native.PURE_ENV: "1"}, manifest)
    assert fatal and line is not None and "pkg.a is compiled" in line


def test_the_report_lists_every_module():
    lines = native.report().splitlines()
    assert len(lines) == len(native.MODULES) + 1
    for rel, line in zip(native.MODULES, lines):
        assert line.startswith(native.module_name(rel) + ": ")
        assert ("compiled (" in line) == line.split(": ")[-1].endswith(SUFFIX) or "STALE" in line


def test_without_a_build_required_the_command_and_the_check_fail_in_one_line(tmp_path):
    """The plain copy (no build in it), but without ABS_BENCH_PURE: a required build is missing."""
    env = {**native.plain_env(), native.REQUIRE_ENV: "1"}
    del env[native.PURE_ENV]
    run = {cmd: subprocess.run([sys.executable, "-m", cmd, *args], capture_output=True, text=True, env=env,
                               cwd=tmp_path, timeout=120)  # fmt: skip
           for cmd, args in (("tools.native", []), ("tools.cli", ["--help"]))}
    report, cli = run["tools.native"], run["tools.cli"]
    assert report.returncode == 1 and report.stdout.splitlines()[-1].startswith("error: "), report.stdout
    assert cli.returncode == 1 and cli.stdout == "", cli.stdout  # before any command runs
    assert cli.stderr.count("\n") == 1 and cli.stderr.startswith("abs-bench: error: "), cli.stderr
    for done in run.values():
        assert "make native" in done.stdout + done.stderr and "Traceback" not in done.stderr


def test_plain_env_runs_every_module_as_plain_python(tmp_path):
    code = "from tools import native; print(native.status()[1]); print(native.report())"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=native.plain_env(),
                          cwd=ROOT, timeout=120, check=True)  # fmt: skip
    status, *lines = done.stdout.splitlines()
    assert status.startswith("off"), status
    assert lines[-1] == f"0 of {len(native.MODULES)} modules compiled", done.stdout


# -- the build in use ---------------------------------------------------------------------


def test_the_build_is_in_use_and_fresh_when_required():
    if os.environ.get(native.REQUIRE_ENV) != "1":
        pytest.skip(f"{native.REQUIRE_ENV} is not set: the build is optional here ({native.status()[1]})")
    _need_build()
    mods = native.survey(thorough=True)
    assert native.problems(mods) == []
    assert all(m.compiled for m in mods), [m.line() for m in mods if not m.compiled]


def test_compiled_and_plain_python_give_the_same_lockstep_trace():
    """The in-process lockstep of paper-fig6 (tone wheel, b2N change, icy patch) here and in a
    fresh interpreter on plain Python (``native.plain_env``): every column equal to the last bit."""
    _need_build()
    doc = load("paper-fig6")
    here = run_lockstep(doc, max_periods=600).trace()
    code = ("import json, sys; from scenarios.reader import load; from tools.sim.lockstep import run_lockstep; "
            "from tools import native; t = run_lockstep(load('paper-fig6'), max_periods=600).trace(); "
            "print(json.dumps({'compiled': native.compiled(), 'trace': {k: v.tolist() for k, v in t.items()}}))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env=native.plain_env(), check=True)  # fmt: skip
    other = json.loads(done.stdout)
    assert other["compiled"] is False
    assert set(other["trace"]) == set(here)
    for column, values in here.items():
        np.testing.assert_array_equal(np.asarray(other["trace"][column], dtype=float), values, err_msg=column)


# -- a compiled, non-editable install ---------------------------------------------------

# What the build copies of the checkout: no venv, no build, no in-tree extension modules.
_NOT_SOURCES = shutil.ignore_patterns(".git", ".venv", "build", "out", "tests", "__pycache__", "*.egg-info",
                                      ".*cache", ".hypothesis", f"*{SUFFIX}", native.MANIFEST_NAME)  # fmt: skip


@pytest.mark.slow
def test_a_compiled_pip_install_runs_from_its_site_packages(tmp_path):
    """``ABS_BENCH_MYPYC=1 pip install .`` (not editable) into a fresh venv, then from outside
    the checkout: every one of MODULES is an extension module in that venv's site-packages,
    fresh, and a short lockstep run works. The C is compiled at -O0 (ABS_BENCH_MYPYC_OPT=0):
    the same modules, a fraction of the compile time."""
    required = os.environ.get(native.REQUIRE_ENV) == "1"
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        (pytest.fail if required else pytest.skip)("no C compiler for mypyc")
    try:
        import mypyc.build  # noqa: F401
    except ImportError:
        (pytest.fail if required else pytest.skip)("mypy (with mypyc) is not installed: pip install -e '.[native]'")
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=_NOT_SOURCES)  # pip builds in the source folder: not in the checkout
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())  # fmt: skip
    # The project venv's packages (pip, mypy, setuptools, numpy...) after the new venv's own:
    # no download, and no .pth of that venv runs (so not its editable install of abs-bench).
    (site / "abs-bench-deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "ABS_BENCH_"))}
    build = subprocess.run([py, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", str(src)],
                           capture_output=True, text=True, timeout=900,
                           env={**env, native.MYPYC_ENV: "1", "ABS_BENCH_MYPYC_OPT": "0"})  # fmt: skip
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    code = (f"import json; {LOCKSTEP_SNIPPET}; from tools import native; native.check(); "
            "print(json.dumps([[m.origin, m.compiled, m.stale] for m in native.survey(thorough=True)]))")
    done = subprocess.run([py, "-c", code], capture_output=True, text=True, cwd=elsewhere, timeout=300,
                          env={**env, native.REQUIRE_ENV: "1"})  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert done.stderr == "", done.stderr  # the start-up check is quiet: the build is fresh
    mods = json.loads(done.stdout.splitlines()[-1])
    assert len(mods) == len(native.MODULES)
    for (origin, compiled, stale), rel in zip(mods, native.MODULES):
        assert compiled and stale is None, (rel, origin, stale)
        assert Path(origin).parent == site / Path(rel).parent and origin.endswith(SUFFIX), (rel, origin)
    report = subprocess.run([py, "-m", "tools.native"], capture_output=True, text=True, cwd=elsewhere,
                            env={**env, native.REQUIRE_ENV: "1"}, timeout=120)  # fmt: skip
    assert report.returncode == 0 and "(site-packages)" in report.stdout, report.stdout + report.stderr
