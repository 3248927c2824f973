"""``--set TABLE.KEY=VALUE``: one scenario key overridden from the command line.

The value is written as in a scenario file (``--set vehicle.M_v="1950 kg"``, or without
the quotes, ``--set vehicle.M_v=1950 kg``; ``--set observer.adapt=false``;
``--set ecu.actuator.tau="10 ms"``): it is read as a TOML value, and as a string when it
is not one. The overridden document is then read and checked like a file, so a wrong key
or value gets the same one-line error, which names the override.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from typing import Any, Iterable

from .reader import SECTIONS, Document, ScenarioError


@dataclass(frozen=True)
class Override:
    """One ``TABLE[.SUB].KEY=VALUE``: the key's path and its value as TOML gives it."""

    path: tuple[str, ...]
    value: Any
    text: str  # as given, for messages

    @property
    def key(self) -> str:
        return ".".join(self.path)


def parse_override(text: str) -> Override:
    """``TABLE.KEY=VALUE`` -> Override; ScenarioError (one line) when it is not of that form."""
    key, sep, raw = text.partition("=")
    path = tuple(p.strip() for p in key.split("."))
    if not sep or len(path) < 2 or not all(path) or not raw.strip():
        raise ScenarioError(f"--set {text!r}: expected TABLE.KEY=VALUE, e.g. vehicle.M_v=\"1950 kg\"")
    if path[0] not in SECTIONS or path[0] == "faults":
        raise ScenarioError(f"--set {text!r}: no table [{path[0]}] (tables: {', '.join(s for s in SECTIONS if s != 'faults')})")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a quantity written without its quotes: 1950 kg
    return Override(path, value, text)


def apply_overrides(doc: Document, overrides: Iterable[Override | str]) -> Document:
    """A copy of ``doc`` with each override set (later ones win); the path stays, and the
    document remembers the overrides so that its errors can name them."""
    data = _copy(doc.data)
    done: list[str] = []
    for o in overrides:
        o = parse_override(o) if isinstance(o, str) else o
        table = data
        for i, part in enumerate(o.path[:-1]):
            nxt = table.setdefault(part, {})
            if not isinstance(nxt, dict):
                where = ".".join(o.path[: i + 1])
                raise ScenarioError(f"--set {o.text!r}: {where} is a value, not a table")
            table = nxt
        table[o.path[-1]] = o.value
        done.append(o.key)
    return Document(doc.path, data, tuple(doc.overrides) + tuple(done))


def _copy(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return value


SET_HELP = 'override a scenario key, TABLE.KEY=VALUE with the value as a file writes it (repeatable), e.g. --set vehicle.M_v="1950 kg"'


def add_set_argument(parser: Any) -> None:
    """``--set TABLE.KEY=VALUE`` (repeatable) on an argparse parser, as every command spells it."""
    parser.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE", dest="sets", help=SET_HELP)


def load_with(name_or_path: str, sets: Iterable[str] = ()) -> Document:
    """A scenario (built-in name or path) with the ``--set`` overrides applied."""
    from .reader import load

    return apply_overrides(load(name_or_path), list(sets))
