"""Where the mypyc-compiled build of the hot modules is, and whether to use it.

``make native`` (``tools/native_build.py``) compiles the per-frame and per-period
modules (the nodes' shells, the codec, the plant and ECU cores) with mypyc into
``build/native/<package>/`` and writes ``build/native/manifest.json`` with the SHA-256
of every source it compiled. Each package puts that folder in front of its
``__path__`` (``use_compiled``), so its compiled modules are imported instead of the
``.py`` files, but only while every recorded source is unchanged: an edited source
makes the whole build stale and everything runs as plain Python until the next
``make native``. The Python sources stay the reference; the compiled modules are the
same code, type-checked and turned into C. ``ABS_BENCH_PURE=1`` turns the build off.

This sits in ``dbc`` because it is the one package that both nodes and the tools import
first; it imports nothing of the project.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUILD_DIR = ROOT / "build" / "native"
MANIFEST = BUILD_DIR / "manifest.json"
PURE_ENV = "ABS_BENCH_PURE"
# What the build compiles: the per-frame and per-period path of a lockstep or real-time
# period (the codec and E2E checks, both nodes' shells, the plant core, the ECU's
# controller, observers and diagnostics, the in-process link).
MODULES = (
    "dbc/codec.py", "dbc/e2e.py", "dbc/rawcan.py", "dbc/sequence.py",
    "ecu/bus_node.py", "ecu/core.py", "ecu/diagnostics.py", "ecu/ekf.py", "ecu/model.py", "ecu/observer.py",
    "ecu/record.py", "ecu/shell.py", "ecu/sliding_controller.py", "ecu/sliding_observer.py", "ecu/supervisor.py",
    "plant_emulator/actuator.py", "plant_emulator/bus_node.py", "plant_emulator/dynamics.py", "plant_emulator/plant.py",
    "plant_emulator/record.py", "plant_emulator/road.py", "plant_emulator/sensor.py", "plant_emulator/shell.py",
    "plant_emulator/tyre.py", "tools/sim/lockstep.py",
)  # fmt: skip


def source_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def build_tag() -> str:
    """The interpreter a build is for: an extension module of another one cannot load."""
    return f"{sys.implementation.cache_tag}-{sys.platform}"


def read_manifest() -> tuple[dict | None, str]:
    """The build's manifest, or None and why there is none to use."""
    try:
        return json.loads(MANIFEST.read_text()), ""
    except FileNotFoundError:
        return None, "not built (make native)"
    except (OSError, ValueError) as exc:
        return None, f"unreadable manifest {MANIFEST}: {exc}"


def stale_reason(manifest: dict) -> str | None:
    """Why a build no longer matches this interpreter and these sources, or None."""
    if manifest.get("tag") != build_tag():
        return f"built for {manifest.get('tag')}, this is {build_tag()}"
    if set(manifest.get("sources", {})) != set(MODULES):
        return "stale: the build holds other modules than dbc.native.MODULES (make native)"
    for rel, digest in manifest.get("sources", {}).items():
        src = ROOT / rel
        if not src.is_file() or source_digest(src) != digest:
            return f"stale: {rel} changed since the build (make native)"
    return None


@lru_cache(maxsize=1)
def status() -> tuple[bool, str]:
    """(use the compiled build, why or why not), decided once per process."""
    if os.environ.get(PURE_ENV, "") not in ("", "0"):
        return False, f"off ({PURE_ENV}=1)"
    manifest, why = read_manifest()
    if manifest is None:
        return False, why
    stale = stale_reason(manifest)
    if stale:
        return False, stale
    return True, f"mypyc {manifest.get('mypy', '?')}, {len(manifest.get('sources', {}))} modules"


def compiled() -> bool:
    return status()[0]


def use_compiled(package: str, path: list[str]) -> list[str]:
    """A package's ``__path__`` with its compiled folder first when the build is fresh."""
    folder = BUILD_DIR / package.replace(".", "/")
    if compiled() and folder.is_dir():
        return [str(folder), *path]
    return path
