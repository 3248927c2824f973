"""Shared test helpers: running built-in or edited scenarios offline."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from scenarios.reader import load, resolve
from tools.sim.offline import OfflineRun, bus_quantiser, simulate


@lru_cache(maxsize=None)
def run_builtin(name: str) -> OfflineRun:
    """An offline run of a built-in scenario as ``abs-bench sim`` does it (values rounded as
    the DBC carries them), cached across tests (they only read it)."""
    return simulate(load(name), quantiser=bus_quantiser())


def edited(tmp_path: Path, name: str, replace: dict[str, str] | None = None, append: str = "") -> Path:
    """A copy of a built-in scenario with text replaced and/or appended."""
    text = resolve(name).read_text()
    for old, new in (replace or {}).items():
        assert old in text, old
        text = text.replace(old, new)
    out = tmp_path / f"{name}-edited.toml"
    out.write_text(text + append)
    return out


def sign_changes(x: np.ndarray, eps: float = 1e-9) -> int:
    """How often x changes sign, ignoring near-zero samples."""
    sig = np.sign(x[np.abs(x) > eps])
    return int(np.sum(sig[1:] != sig[:-1]))
