"""Which kernel modules the guest loads, in what order, and how they are copied into the initramfs."""

from __future__ import annotations

import gzip
import lzma
import shutil
import subprocess
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from tools.errors import BenchError

# What the guest needs: virtio PCI + 9p for the host root, the CAN stack, vcan.
# can-bcm carries python-can's periodic sends, can-isotp the kernel's ISO-TP sockets (the
# UDS tester, isotpsend/isotprecv); dependencies are added from modules.dep.
DEFAULT_MODULES: tuple[str, ...] = (
    "virtio_ring", "virtio", "virtio_pci_legacy_dev", "virtio_pci_modern_dev", "virtio_pci",
    "netfs", "fscache", "9pnet", "9pnet_virtio", "9p",
    "can", "can-raw", "can-bcm", "can-gw", "can-dev", "vcan", "can-isotp",
)


def module_name(path: str) -> str:
    """The kernel's name for a module file: ``kernel/net/can/can-raw.ko.xz`` -> ``can_raw``."""
    base = path.rsplit("/", 1)[-1]
    return base.split(".ko", 1)[0].replace("-", "_")


def parse_modules_dep(text: str) -> dict[str, list[str]]:
    """``modules.dep`` as {module path: its dependency paths}, paths relative to lib/modules/REL."""
    deps: dict[str, list[str]] = {}
    for line in text.splitlines():
        if ":" in line:
            path, rest = line.split(":", 1)
            deps[path.strip()] = rest.split()
    return deps


def resolve(requested: Sequence[str], deps: Mapping[str, list[str]], builtin: Iterable[str] = ()) -> list[str]:
    """Module paths in load order: each module after its dependencies, each once, built-ins skipped.

    ``requested`` keeps its own order where dependencies allow. modules.dep lists a module's
    dependencies so that the last must be loaded first, hence the reversed walk.
    """
    by_name = {module_name(path): path for path in deps}
    builtin_names = {module_name(path) for path in builtin}
    order: list[str] = []

    def visit(path: str, chain: tuple[str, ...]) -> None:
        if path in order:
            return
        if path in chain:
            raise BenchError(f"modules.dep has a dependency loop through {module_name(path)}")
        for dep in reversed(deps.get(path, [])):
            visit(dep, chain + (path,))
        order.append(path)

    for name in requested:
        key = module_name(name)
        if key in builtin_names:
            continue
        if key not in by_name:
            raise BenchError(f"the guest kernel has no module {name} (neither in modules.dep nor built in)")
        visit(by_name[key], ())
    return order


def load_order(modules_dir: Path, release: str, requested: Sequence[str]) -> list[Path]:
    """Run ``depmod -b`` on an unpacked kernel, then resolve ``requested`` to files in load order."""
    base = modules_dir.parents[2]  # ROOT/lib/modules/REL -> ROOT
    try:
        done = subprocess.run(["depmod", "-b", str(base), release], capture_output=True, text=True)
    except FileNotFoundError:
        done = None
    if done is None or done.returncode != 0:
        why = "depmod not found (apt-get install kmod)" if done is None else done.stderr.strip()
        raise BenchError(f"depmod -b {base} {release} failed: {why}")
    deps = parse_modules_dep((modules_dir / "modules.dep").read_text())
    builtin_file = modules_dir / "modules.builtin"
    builtin = builtin_file.read_text().split() if builtin_file.exists() else []
    return [modules_dir / path for path in resolve(requested, deps, builtin)]


def copy_module(src: Path, dest_dir: Path) -> str:
    """Copy one module into ``dest_dir`` as a plain ``.ko`` (busybox insmod may not decompress).

    Returns the file's stem, which /init passes to insmod.
    """
    stem = src.name.split(".ko", 1)[0]
    dest = dest_dir / f"{stem}.ko"
    suffix = src.name[len(stem):]
    if suffix == ".ko":
        shutil.copyfile(src, dest)
    elif suffix == ".ko.xz":
        dest.write_bytes(lzma.decompress(src.read_bytes()))
    elif suffix == ".ko.gz":
        dest.write_bytes(gzip.decompress(src.read_bytes()))
    elif suffix == ".ko.zst":
        dest.write_bytes(_unzstd(src))
    else:
        raise BenchError(f"unknown module format: {src.name}")
    return stem


def _unzstd(src: Path) -> bytes:
    try:
        return subprocess.run(["zstd", "-dc", str(src)], capture_output=True, check=True).stdout
    except FileNotFoundError:
        raise BenchError(f"{src.name} is zstd-compressed: apt-get install zstd") from None
    except subprocess.CalledProcessError as exc:
        raise BenchError(f"zstd -d {src.name} failed: {exc.stderr.decode(errors='replace').strip()}") from None
