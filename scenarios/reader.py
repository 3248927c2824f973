"""Reading scenario files: TOML with a unit on every physical number.

A quantity is written as a string ``"<number> <unit>"`` (``M_v = "1500 kg"``); a
dimensionless one as a bare number (``lambda_p = 0.17``). Every value is checked at
this edge and converted to SI, so the cores below only see plain floats.

The unit table is closed on purpose: a general units library (pint) would accept any
dimensionally valid spelling, while a scenario should use one of a few spellings per
quantity, so that a typo is an error and not a silent conversion.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Iterable


class ScenarioError(Exception):
    """A scenario file is unreadable or holds a wrong value; the message names file and key."""


# Accepted unit spellings per quantity, each with its factor to SI.
UNITS: dict[str, dict[str, float]] = {
    "s": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    "m": {"m": 1.0, "mm": 1e-3, "km": 1e3},
    "m/s": {"m/s": 1.0, "km/h": 1 / 3.6},
    "m/s^2": {"m/s^2": 1.0},
    "kg": {"kg": 1.0},
    "kg*m^2": {"kg*m^2": 1.0},
    "kg/m": {"kg/m": 1.0},
    "N": {"N": 1.0, "kN": 1e3},
    "N*m": {"N*m": 1.0, "Nm": 1.0},
    "N*m/s": {"N*m/s": 1.0, "Nm/s": 1.0},
    "N*s/rad": {"N*s/rad": 1.0, "N/(rad/s)": 1.0},
    "rad/s": {"rad/s": 1.0, "rpm": 2 * math.pi / 60},
    "1/s": {"1/s": 1.0, "Hz": 1.0},
    "rad/s^2": {"rad/s^2": 1.0},
    "rad^2/s^2": {"rad^2/s^2": 1.0},  # a variance of angular speed (the EKF's R, P0)
    "rad^2/s^3": {"rad^2/s^3": 1.0},  # a noise intensity of angular speed (the EKF's Q)
}

# Top-level sections a scenario may hold, and who reads them.
SECTIONS = {
    "run": "both",
    "vehicle": "both",
    "tyre": "plant",
    "road": "plant",
    "initial": "plant",
    "driver": "plant",
    "actuator": "plant",
    "sensor": "plant",
    "disturbance": "plant",
    "controller": "ecu",
    "observer": "ecu",
    "ecu": "ecu",
    "faults": "bench",
}


def builtin_names() -> list[str]:
    """Names of the scenarios shipped in this package."""
    return sorted(p.name[:-5] for p in resources.files(__package__).iterdir() if p.name.endswith(".toml"))


def resolve(name_or_path: str | Path) -> Path:
    """A built-in scenario name or a path, as a path to an existing file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ScenarioError(f"{p}: no such scenario file")
        return p
    candidate = resources.files(__package__) / f"{name_or_path}.toml"
    if candidate.is_file():
        return Path(str(candidate))
    raise ScenarioError(f"{name_or_path}: no built-in scenario of that name (built-in: {', '.join(builtin_names())})")


@dataclass(frozen=True)
class Document:
    """A parsed scenario file: its path (for messages) and its raw tables."""

    path: Path
    data: dict[str, Any]
    overrides: tuple[str, ...] = ()  # keys set by --set (scenarios.overrides), named in messages

    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def where(self) -> str:
        """The file, and the command-line overrides on it, as error messages name them."""
        return str(self.path) if not self.overrides else f"{self.path} (--set {', '.join(self.overrides)})"

    def with_values(self, section: str, **values: Any) -> "Document":
        """A copy with keys of one section set (as a scenario file would spell them); for
        sweeps over built-in scenarios. The path stays, so messages still name the file."""
        data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.data.items()}
        data[section] = {**data.get(section, {}), **values}
        return Document(self.path, data, self.overrides)

    def section(self, name: str) -> "Section":
        raw = self.data.get(name, {})
        if not isinstance(raw, dict):
            raise ScenarioError(f"{self.where}: [{name}]: must be a table")
        return Section(self.where, name, raw)

    def tables(self, name: str) -> list["Section"]:
        """An array of tables (``[[name]]``), each as a Section."""
        raw = self.data.get(name, [])
        if not isinstance(raw, list) or not all(isinstance(r, dict) for r in raw):
            raise ScenarioError(f"{self.where}: [[{name}]]: must be an array of tables")
        return [Section(self.where, f"{name}[{i}]", r) for i, r in enumerate(raw)]


def load(name_or_path: str | Path) -> Document:
    """Read and parse a scenario; refuse unknown top-level sections."""
    path = resolve(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read: {exc}") from None
    for key in data:
        if key not in SECTIONS:
            raise ScenarioError(f"{path}: [{key}]: unknown section (known: {', '.join(SECTIONS)})")
    return Document(path, data)


def _normalise_unit(unit: str) -> str:
    return "*".join(unit.split())


class Section:
    """One table of a scenario, read key by key.

    Each reader (``quantity``, ``number``, ``integer``, ``choice``, ``flag``, ``text``,
    ``sub``, ``subtables``) reads one key, checks it and records the key as known, whether
    or not the file sets it; ``done`` then refuses any key no reader asked for. Errors are
    ``ScenarioError``s naming the file, the table and the key.
    """

    def __init__(self, path: Path | str, name: str, raw: dict[str, Any]):
        self.path, self.name, self.raw = path, name, raw
        self._known: set[str] = set()

    def __contains__(self, key: str) -> bool:
        return key in self.raw

    def error(self, key: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.path}: [{self.name}] {key}: {problem}")

    def _get(self, key: str, default: Any) -> Any:
        self._known.add(key)
        if key not in self.raw:
            if default is _REQUIRED:
                raise self.error(key, "missing")
            return default
        return self.raw[key]

    def sub(self, key: str) -> "Section":
        """A nested table (``[controller.model]``) as a Section; an empty one if the key is absent."""
        raw = self._get(key, {})
        if not isinstance(raw, dict):
            raise self.error(key, "must be a table")
        return Section(self.path, f"{self.name}.{key}", raw)

    def subtables(self, key: str) -> list["Section"]:
        """A nested array of tables (``[[road.segment]]``), each as a Section; [] if the key is absent."""
        raw = self._get(key, [])
        if not isinstance(raw, list) or not all(isinstance(r, dict) for r in raw):
            raise self.error(key, "must be an array of tables")
        return [Section(self.path, f"{self.name}.{key}[{i}]", r) for i, r in enumerate(raw)]

    def quantity(
        self,
        key: str,
        unit: str,
        default: Any = None,
        *,
        min: float | None = None,
        max: float | None = None,
        positive: bool = False,
    ) -> float:
        """A physical number written ``"<value> <unit>"``, returned in SI.

        ``unit`` names the quantity's SI unit, a key of ``UNITS``; the spelling in the file
        must be one of that entry's (spaces count as ``*``). A bare number is refused
        ("missing unit"). ``default=None`` makes the key required; otherwise an absent key
        returns ``float(default)``, taken as already in SI and not range-checked. A value
        read from the file must be finite and within ``min``/``max`` (after conversion),
        and > 0 if ``positive``.
        """
        raw = self._get(key, _REQUIRED if default is None else _DEFAULT)
        if raw is _DEFAULT:
            return float(default)
        if isinstance(raw, bool) or isinstance(raw, (int, float)):
            raise self.error(key, f"missing unit: write it as \"{raw} {unit}\"")
        if not isinstance(raw, str):
            raise self.error(key, f"expected \"<number> {unit}\", got {raw!r}")
        parts = raw.strip().split(None, 1)
        if len(parts) != 2:
            raise self.error(key, f"missing unit in {raw!r}: write it as \"<number> {unit}\"")
        number, spelled = parts
        try:
            value = float(number)
        except ValueError:
            raise self.error(key, f"not a number: {number!r}") from None
        factors = UNITS[unit]
        u = _normalise_unit(spelled)
        if u not in factors:
            raise self.error(key, f"wrong unit {spelled!r} (accepted: {', '.join(factors)})")
        return self._check(key, value * factors[u], raw, min, max, positive)

    def number(
        self,
        key: str,
        default: Any = None,
        *,
        min: float | None = None,
        max: float | None = None,
        positive: bool = False,
    ) -> float:
        """A dimensionless number, written bare (an int or a float, not a bool or a string).

        ``default=None`` makes the key required; otherwise an absent key returns
        ``float(default)`` unchecked. A value from the file must be finite, within
        ``min``/``max``, and > 0 if ``positive``.
        """
        raw = self._get(key, _REQUIRED if default is None else _DEFAULT)
        if raw is _DEFAULT:
            return float(default)
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise self.error(key, f"expected a dimensionless number, got {raw!r}")
        return self._check(key, float(raw), raw, min, max, positive)

    def integer(self, key: str, default: int | None = None, *, min: int | None = None, max: int | None = None) -> int:
        """A whole number written as a TOML integer (not a float or a bool), within ``min``/``max``.

        ``default=None`` makes the key required; otherwise an absent key returns ``int(default)`` unchecked.
        """
        raw = self._get(key, _REQUIRED if default is None else _DEFAULT)
        if raw is _DEFAULT:
            return int(default)  # type: ignore[arg-type]
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise self.error(key, f"expected a whole number, got {raw!r}")
        self._check(key, float(raw), raw, min, max, False)
        return raw

    def choice(self, key: str, options: Iterable[str], default: str | None = None) -> str:
        """One of ``options``; ``default=None`` makes the key required. An absent key gives
        ``default``, which is checked against ``options`` like a value from the file."""
        options = tuple(options)
        raw = self._get(key, _REQUIRED if default is None else default)
        if raw not in options:
            raise self.error(key, f"{raw!r} is not one of {', '.join(options)}")
        return raw

    def flag(self, key: str, default: bool) -> bool:
        """A TOML boolean (true or false); ``default`` when the key is absent."""
        raw = self._get(key, default)
        if not isinstance(raw, bool):
            raise self.error(key, f"expected true or false, got {raw!r}")
        return raw

    def text(self, key: str, default: str = "") -> str:
        """A string, returned as written; ``default`` (empty) when the key is absent."""
        raw = self._get(key, default)
        if not isinstance(raw, str):
            raise self.error(key, f"expected a string, got {raw!r}")
        return raw

    def done(self) -> None:
        """Raise ``ScenarioError`` for a key of this table that no reader asked for (the
        first in sorted order, with the known keys listed): a typo must not pass silently."""
        unknown = sorted(set(self.raw) - self._known)
        if unknown:
            raise self.error(unknown[0], f"unknown key (known: {', '.join(sorted(self._known)) or 'none'})")

    def _check(self, key: str, value: float, raw: Any, lo: float | None, hi: float | None, positive: bool) -> float:
        if not math.isfinite(value):
            raise self.error(key, f"not a finite number: {raw!r}")
        if positive and value <= 0:
            raise self.error(key, f"must be > 0, got {raw!r}")
        if lo is not None and value < lo:
            raise self.error(key, f"must be >= {lo:g}, got {raw!r}")
        if hi is not None and value > hi:
            raise self.error(key, f"must be <= {hi:g}, got {raw!r}")
        return value


class _Sentinel:
    pass


_REQUIRED = _Sentinel()
_DEFAULT = _Sentinel()
