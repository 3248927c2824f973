"""Whether this host has what the QEMU guest needs: QEMU and a few Debian tools."""

from __future__ import annotations

import os
import shutil
import struct
from pathlib import Path

from .initramfs import find_busybox

INSTALL_LINE = "apt-get install qemu-system-x86 busybox-static cpio kmod can-utils"
_SBIN = "/usr/local/sbin:/usr/sbin:/sbin"  # depmod lives there; a user's PATH may lack it
_PT_INTERP = 3


def which(name: str) -> str | None:
    """``shutil.which`` that also looks in the sbin folders."""
    return shutil.which(name, path=f"{os.environ.get('PATH', '')}:{_SBIN}")


def is_static_elf(path: Path) -> bool:
    """True for an ELF executable with no program interpreter (a static binary)."""
    try:
        with open(path, "rb") as f:
            head = f.read(64)
            if head[:4] != b"\x7fELF" or head[4] != 2:  # 64-bit only: the guest is x86_64
                return False
            phoff, = struct.unpack_from("<Q", head, 0x20)
            phentsize, phnum = struct.unpack_from("<HH", head, 0x36)
            f.seek(phoff)
            table = f.read(phentsize * phnum)
    except OSError:
        return False
    types = (struct.unpack_from("<I", table, i * phentsize)[0] for i in range(phnum))
    return _PT_INTERP not in types


def available() -> tuple[bool, str]:
    """Can ``run_in_guest`` work here? The string names what is found, or what is missing and
    the exact ``apt-get install`` line that brings it."""
    missing = []
    if which("qemu-system-x86_64") is None:
        missing.append("qemu-system-x86 (qemu-system-x86_64)")
    busybox = find_busybox()
    if busybox is None or not is_static_elf(busybox):
        missing.append("busybox-static (a static busybox)" if busybox else "busybox-static")
    for tool, package in (("cpio", "cpio"), ("depmod", "kmod"), ("candump", "can-utils"), ("cansend", "can-utils")):
        if which(tool) is None and package not in " ".join(missing):
            missing.append(f"{package} ({tool})")
    debian = [tool for tool in ("apt-get", "apt-cache", "dpkg") if which(tool) is None]
    if debian:
        missing.append(f"a Debian-based host ({', '.join(debian)})")
    if missing:
        return False, f"missing {', '.join(missing)}; install with: {INSTALL_LINE}"
    return True, "qemu-system-x86_64, busybox-static, cpio, kmod, can-utils and apt are installed"
