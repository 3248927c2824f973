"""Debian's amd64 kernel, downloaded (never installed) with apt-get and unpacked into the cache."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from tools.errors import BenchError

META_PACKAGE = "linux-image-amd64"
# "  Depends: linux-image-6.1.0-58-amd64"; the release must end in -amd64 (not -unsigned, not <virtual>).
_DEPENDS_RE = re.compile(r"^\s*\|?Depends:\s*linux-image-(\d[\w.+~-]*-amd64)\s*$", re.MULTILINE)
_UPDATE_HINT = "run `sudo apt-get update` first"


@dataclass(frozen=True)
class Kernel:
    """An unpacked kernel package: ``release`` is the name under lib/modules, e.g. 6.1.0-58-amd64."""

    release: str
    root: Path

    @property
    def vmlinuz(self) -> Path:
        return self.root / "boot" / f"vmlinuz-{self.release}"

    @property
    def modules_dir(self) -> Path:
        return self.root / "lib" / "modules" / self.release


def parse_depends(text: str) -> str | None:
    """The kernel release named by ``apt-cache depends linux-image-amd64`` output, or None."""
    match = _DEPENDS_RE.search(text)
    return match.group(1) if match else None


def _apt_stamp() -> list[int]:
    """Changes whenever ``apt-get update`` (or a pin) could change apt-cache's answer."""
    paths = ("/var/lib/apt/lists", "/etc/apt/preferences", "/etc/apt/preferences.d", "/etc/apt/sources.list.d")
    return [os.stat(p).st_mtime_ns if os.path.exists(p) else 0 for p in paths]


def lookup_release(cache: Path | None = None) -> str:
    """Ask apt-cache which kernel release the ``linux-image-amd64`` meta package points at.

    With ``cache``, the answer is remembered until apt's lists change (apt-cache takes ~0.8 s).
    """
    memo = cache / "release.json" if cache else None
    stamp = _apt_stamp()
    if memo is not None:
        try:
            saved = json.loads(memo.read_text())
            if saved["stamp"] == stamp:
                return str(saved["release"])
        except (OSError, ValueError, KeyError, TypeError):
            pass
    release = _ask_apt_cache()
    if memo is not None:
        memo.write_text(json.dumps({"stamp": stamp, "release": release}))
    return release


def _ask_apt_cache() -> str:
    try:
        done = subprocess.run(
            ["apt-cache", "depends", META_PACKAGE], capture_output=True, text=True, timeout=60
        )
    except FileNotFoundError:
        raise BenchError("apt-cache not found: the QEMU guest needs a Debian-based host") from None
    release = parse_depends(done.stdout) if done.returncode == 0 else None
    if release is None:
        raise BenchError(f"apt-cache finds no {META_PACKAGE} package; {_UPDATE_HINT}")
    return release


def cached_kernels(cache: Path) -> list[Kernel]:
    """Kernels already unpacked in the cache, newest first."""
    found = []
    for folder in cache.glob("kernel-*"):
        kernel = Kernel(folder.name.removeprefix("kernel-"), folder)
        if kernel.vmlinuz.is_file():
            found.append(kernel)
    return sorted(found, key=lambda k: k.root.stat().st_mtime, reverse=True)


def fetch(cache: Path) -> Kernel:
    """The current Debian kernel, unpacked in ``cache`` (downloaded on first use)."""
    try:
        release = lookup_release(cache)
        kernel = Kernel(release, cache / f"kernel-{release}")
        if not kernel.vmlinuz.is_file():
            _download_and_unpack(release, kernel.root)
        return kernel
    except BenchError as exc:
        # Offline, or apt lists cleaned, with a kernel already cached: run on it rather than fail.
        cached = cached_kernels(cache)
        if not cached:
            raise
        print(f"vcan vm: {exc}; using cached kernel {cached[0].release}", file=sys.stderr)
        return cached[0]


def _download_and_unpack(release: str, dest: Path) -> None:
    package = f"linux-image-{release}"
    print(f"vcan vm: downloading {package} into {dest.parent}", file=sys.stderr)
    with tempfile.TemporaryDirectory(dir=dest.parent, prefix=".fetch-") as tmp:
        _run(["apt-get", "download", package], cwd=tmp, what=f"apt-get download {package}")
        debs = sorted(Path(tmp).glob("*.deb"))
        if len(debs) != 1:
            raise BenchError(f"apt-get download {package} produced no .deb; {_UPDATE_HINT}")
        tree = Path(tmp) / "tree"
        _run(["dpkg", "-x", str(debs[0]), str(tree)], cwd=tmp, what="dpkg -x")
        _link_module_dirs(tree)
        if not (tree / "boot" / f"vmlinuz-{release}").is_file():
            raise BenchError(f"{package} holds no boot/vmlinuz-{release}")
        tree.rename(dest)  # atomic: a half-unpacked tree is never seen as cached


def _link_module_dirs(tree: Path) -> None:
    """Make lib/modules and usr/lib/modules both resolve, whichever the package uses (usrmerge)."""
    lib, usr_lib = tree / "lib" / "modules", tree / "usr" / "lib" / "modules"
    if usr_lib.is_dir() and not lib.exists():
        lib.parent.mkdir(parents=True, exist_ok=True)
        lib.symlink_to("../usr/lib/modules")
    elif lib.is_dir() and not usr_lib.exists():
        usr_lib.parent.mkdir(parents=True, exist_ok=True)
        usr_lib.symlink_to("../../lib/modules")


def _run(argv: list[str], *, cwd: str, what: str) -> None:
    try:
        done = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=900)
    except FileNotFoundError:
        raise BenchError(f"{argv[0]} not found: the QEMU guest needs a Debian-based host") from None
    except subprocess.TimeoutExpired:
        raise BenchError(f"{what} took more than 900 s") from None
    if done.returncode != 0:
        lines = [ln for ln in done.stderr.splitlines() if ln.startswith("E:")] or done.stderr.splitlines()
        raise BenchError(f"{what} failed: {lines[-1] if lines else f'exit status {done.returncode}'}")
