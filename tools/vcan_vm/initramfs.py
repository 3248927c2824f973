"""Build the guest's initramfs once per kernel release and module list, and cache it."""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from tools.errors import BenchError

from . import modules as mods
from .initscript import INIT_TEMPLATE, render_init
from .kernel import Kernel

FORMAT = 1  # bump when the layout of the initramfs changes in a way the key does not see


def find_busybox() -> Path | None:
    """The busybox binary to copy into the guest (busybox-static installs /bin/busybox)."""
    found = shutil.which("busybox") or ("/bin/busybox" if os.path.exists("/bin/busybox") else None)
    return Path(found) if found else None


def cache_key(release: str, module_list: Sequence[str], busybox_digest: str = "") -> str:
    """A short hash of everything the initramfs is made from: a different list gives a new file."""
    blob = json.dumps([FORMAT, release, list(module_list), INIT_TEMPLATE, busybox_digest])
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def initramfs_name(release: str, key: str) -> str:
    """The cached file's name, e.g. ``initramfs-6.1.0-58-amd64-0123abcd....cpio.gz``."""
    return f"initramfs-{release}-{key}.cpio.gz"


def ensure(kernel: Kernel, cache: Path, module_list: Sequence[str] = mods.DEFAULT_MODULES) -> Path:
    """The cached initramfs for ``kernel`` and ``module_list``, built now if missing."""
    busybox = find_busybox()
    if busybox is None:
        raise BenchError("busybox not found: apt-get install busybox-static")
    digest = hashlib.sha256(busybox.read_bytes()).hexdigest()
    target = cache / initramfs_name(kernel.release, cache_key(kernel.release, module_list, digest))
    if target.is_file():
        return target
    print(f"vcan vm: building {target.name}", file=sys.stderr)
    with tempfile.TemporaryDirectory(dir=cache, prefix=".initramfs-") as tmp:
        staging = Path(tmp) / "root"
        _populate(staging, kernel, module_list, busybox)
        packed = Path(tmp) / "initramfs.cpio.gz"
        packed.write_bytes(gzip.compress(_cpio(staging), compresslevel=1, mtime=0))
        os.replace(packed, target)  # atomic: readers see the whole file or none
    return target


def _populate(staging: Path, kernel: Kernel, module_list: Sequence[str], busybox: Path) -> None:
    for folder in ("bin", "dev", "proc", "sys", "newroot", "lib/modules"):
        (staging / folder).mkdir(parents=True, exist_ok=True)
    shutil.copyfile(busybox, staging / "bin" / "busybox")
    (staging / "bin" / "busybox").chmod(0o755)
    files = mods.load_order(kernel.modules_dir, kernel.release, module_list)
    stems = [mods.copy_module(path, staging / "lib" / "modules") for path in files]
    init = staging / "init"
    init.write_text(render_init(stems))
    init.chmod(0o755)


def _cpio(staging: Path) -> bytes:
    """``find . | cpio -o -H newc``, sorted for a reproducible archive, all files owned by root."""
    names = sorted(str(p.relative_to(staging)) for p in staging.rglob("*"))
    listing = "\n".join(["."] + names) + "\n"
    try:
        done = subprocess.run(
            ["cpio", "-o", "-H", "newc", "-R", "0:0", "--quiet"],
            cwd=staging, input=listing.encode(), capture_output=True,
        )
    except FileNotFoundError:
        raise BenchError("cpio not found: apt-get install cpio") from None
    if done.returncode != 0:
        raise BenchError(f"cpio failed: {done.stderr.decode(errors='replace').strip()}")
    return done.stdout
