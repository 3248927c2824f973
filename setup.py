"""Build abs-bench as plain Python or, with ``ABS_BENCH_MYPYC=1``, with the hot modules compiled.

The metadata is in pyproject.toml; this file only adds the mypyc extension modules, as
mypy (``MYPY_USE_MYPYC``) and tomli (``TOMLI_USE_MYPYC``) do. The modules are
``tools/native.py``'s ``MODULES``, loaded by path: importing a project package here would
load the very modules being compiled.

* ``pip install .``: plain Python.
* ``ABS_BENCH_MYPYC=1 pip install .``: compiled, from any location; the extension modules
  land in site-packages beside the ``.py`` files, with the build's manifest.
* ``ABS_BENCH_MYPYC=1 python setup.py build_ext --inplace`` (``make native``): the same
  extension modules beside the sources in the tree, for the editable dev install.

mypy is a build requirement only with the switch: ``setup_requires`` is what setuptools'
PEP 517 backend answers to ``get_requires_for_build_wheel``, so an isolated ``pip install .``
fetches mypy only when it compiles, and a plain install does not pay for it (in
``[build-system] requires``, mypy and its dependencies, 68 MB installed, would go into every
isolated build env: 5 s here from a local index, a 4 s plain build made 9 s). The
Makefile instead builds with the venv's own mypy (the ``native`` extra): no second copy,
and the same mypy that type-checks the code compiles it.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys
from pathlib import Path
from types import ModuleType

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent


def _load_native() -> ModuleType:
    """tools/native.py as a module of its own (stdlib only), not as part of the tools package."""
    spec = importlib.util.spec_from_file_location("_abs_bench_native", ROOT / "tools" / "native.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


native = _load_native()
USE_MYPYC = os.environ.get(native.MYPYC_ENV, "") == "1"
OPT_LEVEL = os.environ.get("ABS_BENCH_MYPYC_OPT", "3")  # the slow packaging test builds at 0: same code, faster C compile


class BuildNative(build_ext):
    """``build_ext`` that runs mypyc on MODULES first, then writes the build's manifest.

    mypyc runs here, not when setup.py is loaded: pip loads this file once before mypy is
    installed in the build env, to ask what the build requires."""

    def finalize_options(self) -> None:
        try:
            from mypyc.build import mypycify
        except ImportError:
            sys.exit(f"setup.py: error: {native.MYPYC_ENV}=1 needs mypy (with mypyc) in the build environment: "
                     "pip install mypy, or let pip's isolated build fetch it")  # fmt: skip
        if Path.cwd().resolve() != ROOT:
            sys.exit(f"setup.py: error: run from {ROOT}: mypyc names the modules after their relative paths")
        # Relative paths: setuptools refuses absolute ones in the sources it records (egg-info).
        target = os.path.join(self.get_finalized_command("build").build_base, "mypyc")
        exts = mypycify(["--ignore-missing-imports", *native.MODULES], opt_level=OPT_LEVEL, group_name=native.GROUP,
                        target_dir=target)  # fmt: skip
        self.distribution.ext_modules = self.extensions = exts
        super().finalize_options()
        if self.parallel is None:
            self.parallel = os.cpu_count() or 1  # the modules' small shims beside the group's library

    def run(self) -> None:
        super().run()
        import mypy.version

        doc = native.make_manifest(ROOT, mypy.version.__version__)
        text = json.dumps(doc, indent=1) + "\n"
        targets = [Path(self.build_lib) / "tools"]  # the wheel's (and the install's) copy
        if self.inplace:
            targets.append(ROOT / "tools")  # beside the in-tree extension modules
        for folder in targets:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / native.MANIFEST_NAME).write_text(text)


if USE_MYPYC:
    kwargs = {
        # Asked only where mypy is missing: setuptools warns on setup_requires it must check itself.
        "setup_requires": [] if importlib.util.find_spec("mypyc") else ["mypy>=1.15"],
        # A stand-in until BuildNative.finalize_options asks mypyc: it makes the wheel
        # platform-specific and makes `build` run build_ext at all.
        "ext_modules": [Extension(native.GROUP + "__mypyc", sources=[])],
        "cmdclass": {"build_ext": BuildNative},
        # Apart from the plain build's: setuptools' build/lib keeps whatever a previous
        # build put there, and a plain wheel must not pick up compiled modules.
        "options": {"build": {"build_base": "build/mypyc"}},
    }
else:
    kwargs = {"options": {"build": {"build_base": "build/plain"}}}

setup(**kwargs)
