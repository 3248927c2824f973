"""Loading the bus contract, ``abs_bench.dbc``, and reading its attributes."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

import cantools
from cantools.database.can import Database, Message

# The DBC ships as package data next to this module (pyproject: package-data dbc = ["*.dbc"]).
DBC_PATH: Path = Path(str(resources.files(__package__).joinpath("abs_bench.dbc")))


@lru_cache(maxsize=None)
def load_database(path: str | Path = DBC_PATH) -> Database:
    """The bus contract as a cantools database, loaded strictly (overlaps, ranges) and cached.

    Callers share one object: treat it as read-only.
    """
    db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    assert isinstance(db, Database)
    return db


def _attribute(message: Message, name: str) -> object | None:
    """A DBC message attribute, falling back to its BA_DEF_DEF_ default."""
    dbc = message.dbc
    if dbc is None:
        return None
    if name in dbc.attributes:
        attr = dbc.attributes[name]
        definition = attr.definition
        # Enum attributes are stored as the index into the definition's choices.
        if definition.type_name == "ENUM" and definition.choices is not None:
            return definition.choices[int(attr.value)]
        return attr.value
    default = dbc.attribute_definitions.get(name)
    return None if default is None else default.default_value


def cycle_time_ms(message: Message) -> int:
    """GenMsgCycleTime in ms; 0 for event messages.

    cantools maps 0 to ``message.cycle_time = None``, so read the attribute itself.
    """
    value = _attribute(message, "GenMsgCycleTime")
    if value is None:
        raise ValueError(f"message {message.name} has no GenMsgCycleTime")
    return int(value)  # type: ignore[call-overload]


def send_type(message: Message) -> str:
    """GenMsgSendType: ``Cyclic``, ``Event``, ``IfActive`` or ``NoMsgSendType``."""
    return str(_attribute(message, "GenMsgSendType"))


def e2e_data_ids(message: Message) -> tuple[int, ...] | None:
    """The E2E profile 2 data ID list of a message (16 IDs, index = counter), or None.

    A DBC has no AUTOSAR E2E section, so the contract carries it in two custom message
    attributes: ``E2EProfile`` ("None" or "P02") and ``E2EDataIDList`` (16 comma-separated
    8-bit IDs).
    """
    if _attribute(message, "E2EProfile") != "P02":
        return None
    text = str(_attribute(message, "E2EDataIDList") or "")
    ids = tuple(int(item, 0) for item in text.split(",") if item.strip())
    if len(ids) != 16 or not all(0 <= i <= 0xFF for i in ids):
        raise ValueError(f"message {message.name}: E2EDataIDList must hold 16 IDs 0..255, got {text!r}")
    return ids
