"""The mypyc-compiled build of the hot modules: which they are, and whether this interpreter runs them.

``MODULES`` is the one list of what gets compiled. ``setup.py`` reads it by path and, with
``ABS_BENCH_MYPYC=1``, hands it to mypyc: ``pip install .`` then puts the extension
modules in site-packages beside the ``.py`` files, and ``make native`` builds them in
place, beside the sources in the tree. Either way plain import finds them (an extension
module wins over a ``.py`` file in the same folder); nothing here touches a path, and
importing this module does nothing but define names (stdlib only).

The build writes a manifest (``native_manifest.json`` in this package: SHA-256, size and
mtime of every source, the mypy version, the interpreter's extension suffix) next to the
compiled modules. ``check()`` compares it with the sources cheaply (``os.stat``; a source
is hashed only when its mtime disagrees) and prints one warning line when a compiled module
is stale, that is runs older code than its source. Under ``ABS_BENCH_REQUIRE_NATIVE=1`` a
missing or stale build is an error; under ``ABS_BENCH_PURE=1`` (set by ``plain_env()``)
any compiled module is.

``python -m tools.native`` prints one line per module (compiled or not, and from where);
``python -m tools.native --plain -- CMD ...`` runs CMD on plain Python (see ``plain_env``).
"""

from __future__ import annotations

import atexit
import hashlib
import importlib.machinery
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, TextIO

# What the build compiles: the per-frame and per-period path of a lockstep or real-time
# period (the codec, E2E and sequence rules, both nodes sans I/O and their shells and
# records, the plant core, the ECU's controller, observers, supervisor and diagnostics,
# the in-process lockstep). Repo-relative paths; the build, the checks, the plain-Python
# copy and the Makefile all follow this tuple.
MODULES: tuple[str, ...] = (
    "dbc/bench_rules.py", "dbc/codec.py", "dbc/e2e.py", "dbc/intrusion.py", "dbc/rawcan.py", "dbc/secoc.py",
    "dbc/sequence.py",
    "ecu/baselines.py", "ecu/bus_node.py", "ecu/controller.py", "ecu/core.py", "ecu/diag_board.py", "ecu/diagnostics.py", "ecu/ekf.py", "ecu/lag_bank.py", "ecu/model.py", "ecu/observer.py",
    "ecu/record.py", "ecu/reference_speed.py", "ecu/robust_smc.py", "ecu/shell.py", "ecu/sliding_controller.py", "ecu/sliding_observer.py", "ecu/supervisor.py",
    "plant_emulator/actuator.py", "plant_emulator/bus_node.py", "plant_emulator/dynamics.py", "plant_emulator/plant.py",
    "plant_emulator/record.py", "plant_emulator/road.py", "plant_emulator/sensor.py", "plant_emulator/shell.py",
    "plant_emulator/tyre.py", "tools/sim/lockstep.py",
)  # fmt: skip

# mypyc puts the code of all MODULES in one shared library (so calls between them stay
# native calls); inside a package, because the editable install finds packages, not the
# repo root's loose modules.
GROUP = "tools.native_rt"
MANIFEST_NAME = "native_manifest.json"
MYPYC_ENV = "ABS_BENCH_MYPYC"  # setup.py: compile MODULES
REQUIRE_ENV = "ABS_BENCH_REQUIRE_NATIVE"  # a missing or stale build is an error
PURE_ENV = "ABS_BENCH_PURE"  # this process must run plain Python (plain_env sets it)
FIX = "make native"
PACKAGE_DIR = Path(__file__).resolve().parent
MANIFEST = PACKAGE_DIR / MANIFEST_NAME  # beside this copy of tools: in the tree or in site-packages
EXT_SUFFIXES = tuple(importlib.machinery.EXTENSION_SUFFIXES)


def module_name(rel: str) -> str:
    """``dbc/codec.py`` -> ``dbc.codec``."""
    return rel.removesuffix(".py").replace("/", ".")


def interpreter_tag() -> str:
    """The suffix of the extension modules this interpreter loads (a build for another cannot load)."""
    return str(sysconfig.get_config_var("EXT_SUFFIX") or EXT_SUFFIXES[0])


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def make_manifest(root: Path, mypy_version: str, modules: Sequence[str] = MODULES) -> dict[str, Any]:
    """The manifest of a build of ``modules`` from the sources under ``root`` (setup.py)."""
    sources = {}
    for rel in modules:
        st = (root / rel).stat()
        sources[rel] = {"sha256": digest(root / rel), "size": st.st_size, "mtime_ns": st.st_mtime_ns}
    return {"interpreter": interpreter_tag(), "mypy": mypy_version, "group": GROUP, "sources": sources}


def read_manifest(path: Path | None = None) -> dict[str, Any] | None:
    """The build's manifest (``MANIFEST``), or None when there is none (or it cannot be read)."""
    try:
        doc = json.loads((path or MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and isinstance(doc.get("sources"), dict) else None


def locate(name: str) -> str | None:
    """The file ``import name`` loads, found without importing (running) any package.

    The top-level package is found as import finds it (the editable install's finder, or
    sys.path), the module by the path finder in the folders below it: the packages keep
    their plain ``__path__``. Not from ``sys.modules``: a module that mypyc's shared library
    imported first gets a ``__file__`` and ``__spec__.origin`` beside that library (here
    ``tools/dbc/e2e...so``), which is no file at all."""
    top, *rest = name.split(".")
    try:
        spec = importlib.util.find_spec(top)
        if spec is not None and rest:
            folders = [os.path.join(p, *rest[:-1]) for p in spec.submodule_search_locations or ()]
            spec = importlib.machinery.PathFinder.find_spec(rest[-1], folders)
    except (ImportError, ValueError):
        return None
    return spec.origin if spec is not None else None


def place(origin: str) -> str:
    """Where a module comes from: ``site-packages`` (an installed build) or ``tree`` (a checkout)."""
    parts = Path(origin).parts
    return "site-packages" if "site-packages" in parts or "dist-packages" in parts else "tree"


@dataclass(frozen=True)
class Module:
    """One of MODULES as this interpreter imports it."""

    rel: str
    origin: str | None  # the file import loads, None when not importable
    compiled: bool  # an extension module
    stale: str | None = None  # why the compiled code is older than its source

    @property
    def name(self) -> str:
        return module_name(self.rel)

    def line(self) -> str:
        """One line of ``report()``."""
        if self.origin is None:
            return f"{self.name}: not importable"
        how = f"compiled ({place(self.origin)})" if self.compiled else "plain Python"
        tail = f"; STALE: {self.stale}" if self.stale else ""
        return f"{self.name}: {how}: {self.origin}{tail}"


def _stale(rel: str, origin: str, manifest: dict[str, Any] | None, thorough: bool) -> str | None:
    """Why the compiled ``origin`` of ``rel`` is older than the source beside it, or None."""
    if manifest is None:
        return f"{rel} is compiled but the build has no manifest ({MANIFEST_NAME})"
    entry = manifest["sources"].get(rel)
    if not isinstance(entry, dict):
        return f"{rel} is compiled but not in the build's manifest"
    source = Path(origin).with_name(Path(rel).name)
    try:
        st = source.stat()
    except OSError:
        return f"{rel} is gone since the build"
    changed = f"{rel} changed since the build"
    if st.st_size != entry.get("size"):
        return changed
    # An installed source's mtime is the install's, not the build's: there the size, or
    # the hash when asked, decides. In the tree an unchanged mtime means an unchanged file.
    if not thorough and (place(origin) == "site-packages" or st.st_mtime_ns == entry.get("mtime_ns")):
        return None
    return None if digest(source) == entry.get("sha256") else changed


def survey(modules: Sequence[str] | None = None, manifest_path: Path | None = None, thorough: bool = False,
           find: Callable[[str], str | None] | None = None) -> list[Module]:  # fmt: skip
    """Every one of ``modules``: compiled or not, from where, and whether stale.

    Cheap unless ``thorough``: a stat per source, a hash only where an mtime disagrees.
    ``modules``, ``manifest_path`` and ``find`` default to MODULES, MANIFEST and ``locate``."""
    manifest = read_manifest(manifest_path or MANIFEST)
    find = find or locate
    out = []
    for rel in MODULES if modules is None else modules:
        origin = find(module_name(rel))
        compiled = origin is not None and origin.endswith(EXT_SUFFIXES)
        stale = _stale(rel, origin, manifest, thorough) if compiled and origin is not None else None
        out.append(Module(rel, origin, compiled, stale))
    return out


def problems(mods: Iterable[Module], manifest_path: Path | None = None) -> list[str]:
    """What is wrong with the build these modules come from; empty when fresh or when there is none."""
    mods = list(mods)
    manifest_path = manifest_path or MANIFEST
    compiled = [m for m in mods if m.compiled]
    out = [f"{m.stale} (the compiled module runs the old code)" for m in compiled if m.stale]
    manifest = read_manifest(manifest_path)
    if compiled and len(compiled) < len(mods):
        missing = next(m for m in mods if not m.compiled)
        out.append(f"{missing.rel} is not compiled, though {len(compiled)} of MODULES are (the build predates MODULES)")
    elif not compiled and manifest is not None:
        tag = manifest.get("interpreter")
        why = f"it is for {tag}, this interpreter loads {interpreter_tag()}" if tag != interpreter_tag() \
            else "its compiled modules are gone"  # fmt: skip
        out.append(f"a build exists ({manifest_path.name}) but none of MODULES is compiled: {why}")
    if manifest is not None:
        extra = sorted(set(manifest["sources"]) - {m.rel for m in mods})
        if extra:
            out.append(f"the build holds {extra[0]}, no longer in MODULES")
    return out


def verdict(mods: Sequence[Module], env: Mapping[str, str] | None = None,
            manifest_path: Path | None = None) -> tuple[str | None, bool]:  # fmt: skip
    """(one line on what is wrong or None, whether it is an error) under ``env`` (os.environ)."""
    env = os.environ if env is None else env
    if env.get(PURE_ENV, "") not in ("", "0"):
        compiled = [m for m in mods if m.compiled]
        if compiled:
            return (f"{PURE_ENV}=1 but {compiled[0].name} is compiled ({compiled[0].origin}): run plain Python "
                    "through `python -m tools.native --plain -- CMD`"), True  # fmt: skip
        return None, False
    found = problems(mods, manifest_path)
    required = env.get(REQUIRE_ENV) == "1"
    if found:
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        return f"the mypyc build is stale: {found[0]}{more}: {FIX}", required
    if required and not any(m.compiled for m in mods):
        return f"{REQUIRE_ENV}=1 but the hot modules are not compiled (plain Python): {FIX}", True
    return None, False


def check(prog: str = "abs-bench", stream: TextIO | None = None) -> int | None:
    """The cheap start-up check: print one line on ``stream`` (stderr) if the build is stale
    (or missing when required); return an exit status when that is an error, else None."""
    line, fatal = verdict(survey())
    if line is not None:
        print(f"{prog}: {'error' if fatal else 'warning'}: {line}", file=stream or sys.stderr)
    return 1 if fatal else None


@lru_cache(maxsize=1)
def status() -> tuple[bool, str]:
    """(any of MODULES compiled here, one line saying what runs), decided once per process."""
    mods = survey()
    line, _ = verdict(mods)
    compiled = [m for m in mods if m.compiled]
    if os.environ.get(PURE_ENV, "") not in ("", "0") and not compiled:
        return False, f"off ({PURE_ENV}=1: plain Python sources)"
    if line is not None:
        return bool(compiled), line
    if not compiled:
        return False, f"not built ({FIX})"
    manifest = read_manifest() or {}
    where = place(compiled[0].origin or "")
    return True, f"mypyc {manifest.get('mypy', '?')}, {len(compiled)} modules compiled ({where})"


def compiled() -> bool:
    """Whether any of MODULES runs compiled in this interpreter."""
    return status()[0]


def report(mods: Sequence[Module] | None = None) -> str:
    """One line per module (compiled or not, from where, stale or not), then the verdict;
    thorough: every compiled module's source is hashed."""
    mods = survey(thorough=True) if mods is None else mods
    line, fatal = verdict(mods)
    n = sum(m.compiled for m in mods)
    tail = f"{'error' if fatal else 'warning'}: {line}" if line else f"{n} of {len(mods)} modules compiled"
    return "\n".join([*(m.line() for m in mods), tail])


def plain_tree(dest: Path, modules: Sequence[str] = MODULES) -> Path:
    """Copy the packages that hold ``modules`` into ``dest``, without extension modules or manifest.

    Put first on PYTHONPATH, the copy shadows those packages whole, so every module in them
    imports as plain Python, wherever the build lives (tree or site-packages) and with no
    import hook; the other packages still import from where they are, and are plain anyway."""
    dest.mkdir(parents=True, exist_ok=True)

    def skip(_: str, names: list[str]) -> set[str]:
        return {n for n in names if n.endswith(EXT_SUFFIXES) or n in ("__pycache__", MANIFEST_NAME)}

    for top in sorted({rel.split("/")[0] for rel in modules}):
        spec = importlib.util.find_spec(top)  # a top-level package: finds it, runs nothing
        if spec is None or not spec.submodule_search_locations:
            raise RuntimeError(f"package {top} (of MODULES) not found")
        shutil.copytree(list(spec.submodule_search_locations)[0], dest / top, ignore=skip, dirs_exist_ok=True)
    return dest


@lru_cache(maxsize=1)
def _plain_copy() -> Path:
    tmp = Path(tempfile.mkdtemp(prefix="abs-bench-plain-"))
    atexit.register(shutil.rmtree, tmp, True)
    return plain_tree(tmp)


def plain_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """An environment whose Python processes run MODULES as plain Python beside a build.

    The plain copy (``plain_tree``, made once per process) goes first on PYTHONPATH;
    PYTHONSAFEPATH keeps ``python -c``/``-m`` from putting the working directory (maybe
    the tree, with its build) before it; ``ABS_BENCH_PURE=1`` makes a compiled module
    that still got in an error (``check``, the tests' session start)."""
    env = dict(os.environ if base is None else base)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_plain_copy()), env.get("PYTHONPATH", "")) if p)
    env["PYTHONSAFEPATH"] = "1"
    env[PURE_ENV] = "1"
    return env


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m tools.native`` [``--plain -- CMD ...``]."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["--plain"]:
        cmd = args[2:] if args[1:2] == ["--"] else args[1:]
        if not cmd:
            print("tools.native: error: --plain needs a command: --plain -- CMD ...", file=sys.stderr)
            return 2
        try:
            return subprocess.call(cmd, env=plain_env())
        except OSError as exc:
            print(f"tools.native: error: {cmd[0]}: {exc.strerror}", file=sys.stderr)
            return 127
    if args:
        print(f"tools.native: error: unknown arguments {' '.join(args)} (none, or --plain -- CMD)", file=sys.stderr)
        return 2
    mods = survey(thorough=True)
    print(report(mods))
    return 1 if verdict(mods)[1] else 0


if __name__ == "__main__":
    sys.exit(main())
