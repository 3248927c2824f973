"""An uncompressed, PVH-bootable vmlinux cut out of Debian's bzImage.

Under TCG the bzImage's own XZ decompressor is slow: booting the plain ELF through QEMU's
PVH entry saved about 3 s of a 7 s run here. Falls back to the bzImage when that is not possible.
"""

from __future__ import annotations

import gzip
import lzma
import os
import zlib
from pathlib import Path

from .kernel import Kernel

_XZ_MAGIC = b"\xfd7zXZ\x00"
_GZIP_MAGIC = b"\x1f\x8b\x08"


def extract_vmlinux(bzimage: bytes) -> bytes | None:
    """The ELF kernel inside a bzImage (XZ or gzip payload), or None."""
    for magic, unpack in ((_XZ_MAGIC, _unxz), (_GZIP_MAGIC, _gunzip)):
        at = bzimage.find(magic)
        while at >= 0:  # the magic may also occur by chance before the real payload
            elf = unpack(bzimage[at:])
            if elf is not None and elf[:4] == b"\x7fELF":
                return elf
            at = bzimage.find(magic, at + 1)
    return None


def boot_image(kernel: Kernel) -> Path:
    """The fastest image QEMU can boot for ``kernel``: the cached vmlinux, else the bzImage."""
    target = kernel.root / "boot" / f"vmlinux-{kernel.release}"
    if target.is_file():
        return target
    config = kernel.root / "boot" / f"config-{kernel.release}"
    if not config.is_file() or "\nCONFIG_PVH=y\n" not in config.read_text(errors="replace"):
        return kernel.vmlinuz
    elf = extract_vmlinux(kernel.vmlinuz.read_bytes())
    if elf is None:
        return kernel.vmlinuz
    partial = target.with_name(target.name + ".partial")
    partial.write_bytes(elf)
    os.replace(partial, target)
    return target


def _unxz(data: bytes) -> bytes | None:
    try:
        return lzma.LZMADecompressor().decompress(data)  # stops at the stream's end
    except lzma.LZMAError:
        return None


def _gunzip(data: bytes) -> bytes | None:
    try:
        return zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(data)
    except (zlib.error, gzip.BadGzipFile):
        return None
