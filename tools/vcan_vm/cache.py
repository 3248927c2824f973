"""Where the guest's kernel and initramfs are cached, and the lock that guards building them."""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

CACHE_ENV = "ABS_BENCH_VM_CACHE"


def cache_dir() -> Path:
    """The cache folder: ``$ABS_BENCH_VM_CACHE`` or ``~/.cache/abs-bench/vcan-vm`` (created)."""
    override = os.environ.get(CACHE_ENV)
    path = Path(override).expanduser() if override else Path.home() / ".cache" / "abs-bench" / "vcan-vm"
    path.mkdir(parents=True, exist_ok=True)
    return path.resolve()


@contextmanager
def locked(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``path/.lock`` so two runs never build the same file at once."""
    with open(path / ".lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
