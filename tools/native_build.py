"""Compile the hot modules with mypyc into build/native/ (``make native``).

Run as a script (``python tools/native_build.py``), not as ``-m tools...``: importing the
packages would load the build being replaced. mypyc compiles the per-frame and per-period
modules (``dbc.native.MODULES``) from the same type-annotated sources (no second
implementation); ``dbc/native.py`` decides at import whether the build is used.
Nothing is done while the build matches the sources (``--force`` rebuilds). Exit 1 with
one line when the build fails: the bench still runs, as plain Python.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

os.environ["ABS_BENCH_PURE"] = "1"  # this process must not load the build it replaces
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dbc.native import BUILD_DIR, MANIFEST, MODULES, build_tag, read_manifest, source_digest, stale_reason  # noqa: E402

GROUP = "dbc.native_rt"  # the shared runtime library, imported as dbc.native_rt__mypyc


def build(out: Path, work: Path) -> None:
    from mypyc.build import mypycify
    from setuptools import Distribution

    os.chdir(ROOT)
    exts = mypycify(["--ignore-missing-imports", *MODULES], opt_level="3", target_dir=str(work / "c"),
                    group_name=GROUP)  # fmt: skip
    dist = Distribution({"name": "abs-bench-native", "ext_modules": exts})
    dist.verbose = 0  # one line per module compiled is noise in `make test`
    cmd = dist.get_command_obj("build_ext")
    cmd.build_lib, cmd.build_temp, cmd.inplace, cmd.parallel = str(out), str(work / "obj"), False, os.cpu_count()
    dist.run_command("build_ext")


def main(argv: list[str]) -> int:
    manifest, _ = read_manifest()
    if "--force" not in argv and manifest is not None and stale_reason(manifest) is None:
        print(f"native: up to date ({BUILD_DIR.relative_to(ROOT)})")
        return 0
    try:
        import mypy.version
    except ImportError:
        print("native: error: mypy (with mypyc) is not installed: pip install -e '.[native]'", file=sys.stderr)
        return 1
    BUILD_DIR.parent.mkdir(parents=True, exist_ok=True)
    digests = {rel: source_digest(ROOT / rel) for rel in MODULES}
    with tempfile.TemporaryDirectory(dir=BUILD_DIR.parent, prefix="native-") as tmp:
        out = Path(tmp) / "native"
        try:
            build(out, Path(tmp) / "work")
        except (SystemExit, Exception) as exc:  # mypy's errors end in SystemExit; the compiler's in CompileError
            print(f"native: error: mypyc build failed ({type(exc).__name__}: {exc}); running as plain Python",
                  file=sys.stderr)  # fmt: skip
            return 1
        if any(digests[rel] != source_digest(ROOT / rel) for rel in MODULES):
            print("native: error: a source changed during the build; run it again", file=sys.stderr)
            return 1
        (out / MANIFEST.name).write_text(json.dumps({"tag": build_tag(), "mypy": mypy.version.__version__,
                                                     "sources": digests}, indent=1) + "\n")  # fmt: skip
        # Swap folders whole: a process that has the old build loaded keeps its files
        # (unlinked, not overwritten), and no process sees half a build.
        old = Path(tmp) / "old"
        if BUILD_DIR.exists():
            BUILD_DIR.rename(old)
        out.rename(BUILD_DIR)
    print(f"native: {len(MODULES)} modules compiled with mypyc {mypy.version.__version__} into "
          f"{BUILD_DIR.relative_to(ROOT)}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
