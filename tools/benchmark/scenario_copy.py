"""A built-in scenario with its end time changed, written as a file the node processes can read.

The nodes take ``--scenario NAME|PATH``, so a shortened or lengthened run is a copy of the
scenario's text with the one ``end_time`` line of ``[run]`` replaced (comments and every other
value kept as they are).
"""

from __future__ import annotations

import re
from pathlib import Path

from scenarios.reader import resolve

_END_TIME = re.compile(r'(?m)^end_time\s*=\s*"[^"]*"')


def with_end_time(name: str, seconds: float, out: Path) -> Path:
    """``out/<name>-<seconds>s.toml``: scenario ``name`` ending after ``seconds``."""
    text, n = _END_TIME.subn(f'end_time = "{seconds:g} s"', resolve(name).read_text(), count=1)
    if n != 1:
        raise ValueError(f"scenario {name}: no end_time line to set")
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}-{seconds:g}s.toml"
    path.write_text(text)
    return path
