"""Fast packers derived from the DBC: signal fields and the generated pack/unpack functions.

For each message the codec needs two functions on a 64-bit little-endian word ``w``
(``int.from_bytes(data, "little")``): ``pack(frame) -> int`` and ``unpack(w) -> frame``.
They are generated as Python source from each cantools ``Signal`` (start, length, sign,
scale, offset, min/max) and compiled once at load time, so no bit position is written
by hand and the per-frame path is one expression with no loop or dict per signal.
Only numbers (``repr`` of ints and floats, which round-trips exactly) and the
NamedTuple's own field names go into the source.

The arithmetic is cantools' own, so results are identical to ``Message.encode`` /
``decode(decode_choices=False)``: encode ``round((value - offset) / scale)``, decode
``raw * scale + offset``. Where cantools raises on out-of-range values we saturate
(physical signals) or wrap (integer counters), see :mod:`dbc.messages`.
"""

from __future__ import annotations

import enum
import operator
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, get_type_hints

from cantools.database.can import Message, Signal


class LayoutError(ValueError):
    """The DBC and the Python message types disagree, or a signal is not supported."""


class OutOfRangeError(ValueError):
    """A received raw value lies outside the signal's min/max."""


def field_name(message_name: str, signal_name: str) -> str:
    """``WheelSpeed_Seq`` -> ``seq``; ``WheelSpeedMeas`` -> ``wheel_speed_meas``."""
    name = signal_name.removeprefix(message_name + "_")
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name).lower()


@dataclass(frozen=True)
class Field:
    """One signal as the fast codec sees it."""

    name: str  # NamedTuple field
    signal: Signal
    kind: str  # "float" | "int" | "enum" | "flags"
    py_type: type
    shift: int
    mask: int
    sign: int  # sign bit for signed signals, else 0
    scale: int | float
    offset: int | float
    minimum: int | float  # physical
    maximum: int | float
    raw_min: int
    raw_max: int
    needs_range_check: bool  # decode: the raw range is wider than min/max


def _raw_limits(length: int, signed: bool) -> tuple[int, int]:
    return (-(1 << (length - 1)), (1 << (length - 1)) - 1) if signed else (0, (1 << length) - 1)


def _kind(py_type: type) -> str:
    if isinstance(py_type, type) and issubclass(py_type, enum.IntFlag):
        return "flags"
    if isinstance(py_type, type) and issubclass(py_type, enum.IntEnum):
        return "enum"
    if py_type is int:
        return "int"
    if py_type is float:
        return "float"
    raise LayoutError(f"unsupported field type {py_type!r}")


def build_field(message: Message, signal: Signal, name: str, py_type: type) -> Field:
    """Check one signal against its Python annotation and derive its shift/mask/limits."""
    where = f"{message.name}.{signal.name}"
    if signal.byte_order != "little_endian":
        raise LayoutError(f"{where}: the fast codec supports Intel byte order only")
    if signal.is_float or signal.multiplexer_ids or signal.is_multiplexer:
        raise LayoutError(f"{where}: float and multiplexed signals are not supported")
    kind = _kind(py_type)
    raw_lo, raw_hi = _raw_limits(signal.length, signal.is_signed)
    scale, offset = signal.scale, signal.offset
    identity = scale == 1 and offset == 0
    if kind != "float" and not identity:
        raise LayoutError(f"{where}: an {kind} field needs scale 1 and offset 0")
    lo = signal.minimum if signal.minimum is not None else raw_lo * scale + offset
    hi = signal.maximum if signal.maximum is not None else raw_hi * scale + offset
    rmin, rmax = round((lo - offset) / scale), round((hi - offset) / scale)
    if scale <= 0 or rmin > rmax or rmin < raw_lo or rmax > raw_hi:
        raise LayoutError(f"{where}: min/max [{lo}, {hi}] does not fit {signal.length} bits")
    choices = {int(k): str(v) for k, v in (signal.choices or {}).items()}
    if kind == "enum":
        members = {m.value: m.name for m in py_type}  # type: ignore[attr-defined]
        if choices != members:
            raise LayoutError(f"{where}: VAL_ {choices} differs from {py_type.__name__} {members}")
        if not all(rmin <= v <= rmax for v in members):
            raise LayoutError(f"{where}: a value of {py_type.__name__} is outside min/max")
    elif choices:
        raise LayoutError(f"{where}: has a VAL_ table, so its field must be an IntEnum")
    if kind in ("int", "flags") and (rmin, rmax) != (raw_lo, raw_hi):
        raise LayoutError(f"{where}: a wrapping integer must span its whole raw range")
    if kind == "flags" and signal.length > 16:
        raise LayoutError(f"{where}: a flags field has at most 16 bits")
    return Field(
        name=name,
        signal=signal,
        kind=kind,
        py_type=py_type,
        shift=signal.start,
        mask=(1 << signal.length) - 1,
        sign=(1 << (signal.length - 1)) if signal.is_signed else 0,
        scale=scale,
        offset=offset,
        minimum=lo,
        maximum=hi,
        raw_min=rmin,
        raw_max=rmax,
        needs_range_check=kind == "float" and (rmin, rmax) != (raw_lo, raw_hi),
    )


def message_fields(message: Message, frame_type: type, skip: frozenset[str]) -> list[Field]:
    """The fields of ``frame_type`` matched by name to ``message``'s signals (minus ``skip``)."""
    hints = get_type_hints(frame_type)
    by_name = {
        field_name(message.name, s.name): s for s in message.signals if s.name not in skip
    }
    declared: tuple[str, ...] = frame_type._fields  # type: ignore[attr-defined]
    if set(declared) != set(by_name):
        raise LayoutError(
            f"{frame_type.__name__} fields {sorted(declared)} differ from the DBC signals "
            f"{sorted(by_name)}"
        )
    clash = _RESERVED.intersection(declared)
    if clash:
        raise LayoutError(f"{frame_type.__name__}: field names {sorted(clash)} are reserved")
    return [build_field(message, by_name[n], n, hints[n]) for n in declared]


# Names the generated source uses itself; a field may not shadow them.
_RESERVED = frozenset({"frame", "w", "v", "round"})


# --- source generation -------------------------------------------------------------------
# Each field contributes an expression; `raw_expr(f, v)` turns a value into the raw
# integer (before masking), `value_expr(f, x)` a masked raw integer into the value.
# pack, unpack and quantise are all compositions of these two, so they cannot disagree.


def raw_expr(f: Field, i: int, v: str) -> str:
    """Source of the raw integer for value ``v`` of field number ``i``."""
    if f.kind == "float":
        lo, hi = repr(f.minimum), repr(f.maximum)
        clipped = f"({lo} if {v} < {lo} else {hi} if {v} > {hi} else {v})"  # NaN falls through
        shifted = f"({clipped} - {f.offset!r})" if f.offset else clipped
        return f"round({shifted} / {f.scale!r})"
    if f.kind == "enum":
        return f"_enc{i}[{v}]"  # KeyError for a value outside the table
    # int, flags: the caller's mask makes it wrap; index() takes numpy ints (whose shifts
    # would overflow at 64 bits) and refuses floats
    return f"_index({v})"


def value_expr(f: Field, i: int, x: str) -> str:
    """Source of the value for masked raw integer ``x`` of field number ``i``."""
    if f.sign:
        x = f"(({x} ^ {f.sign:#x}) - {f.sign:#x})"  # sign extension without a branch
    if f.kind == "enum":
        return f"_dec{i}[{x}]"  # KeyError for a value outside the table
    if f.kind == "flags":
        return f"_dec{i}[{x}]"
    if f.kind == "int":
        return x
    if f.needs_range_check:
        x = f"_range({x}, {f.raw_min}, {f.raw_max})"
    scaled = f"{x} * {f.scale!r}"
    return f"{scaled} + {f.offset!r}" if f.offset else scaled


def _namespace(fields: list[Field], frame_type: type | None) -> dict[str, Any]:
    ns: dict[str, Any] = {
        "_new": tuple.__new__,
        "_cls": frame_type,
        "_range": _check_range,
        "_index": operator.index,
        "round": round,
    }
    for i, f in enumerate(fields):
        if f.kind == "enum":
            ns[f"_enc{i}"] = {m.value: m.value for m in f.py_type}  # type: ignore[attr-defined]
            ns[f"_dec{i}"] = {m.value: m for m in f.py_type}  # type: ignore[attr-defined]
        elif f.kind == "flags":
            ns[f"_dec{i}"] = [f.py_type(r) for r in range(f.mask + 1)]
    return ns


def _check_range(raw: int, lo: int, hi: int) -> int:
    if lo <= raw <= hi:
        return raw
    raise OutOfRangeError(raw)


def _signature(arg: str, ns: dict[str, Any], body: str) -> str:
    """``arg`` plus the namespace entries ``body`` uses, as keyword defaults (locals are
    faster than globals on the per-frame path)."""
    used = [k for k in ns if re.search(rf"\b{k}\b", body)]
    return ", ".join([arg, *(f"{k}={k}" for k in used)])


def _compile(source: str, ns: dict[str, Any], name: str) -> Callable[..., Any]:
    exec(compile(source, f"<dbc.layout {name}>", "exec"), ns)  # noqa: S102 - source built above
    fn = ns[name]
    fn.source = source  # for debugging: print(codec.spec(WheelSpeed).pack.source)
    return fn  # type: ignore[no-any-return]


def make_pack(fields: list[Field], frame_type: type) -> Callable[[Any], int]:
    """``pack(frame) -> int``: the frame's signals as a little-endian word (CRC byte 0)."""
    names = ", ".join(f.name for f in fields)
    parts = [
        f"({raw_expr(f, i, f.name)} & {f.mask:#x}) << {f.shift}" for i, f in enumerate(fields)
    ]
    ns = _namespace(fields, frame_type)
    body = f"    {names}, = frame\n    return " + " | ".join(parts) + "\n"
    return _compile(f"def pack({_signature('frame', ns, body)}):\n{body}", ns, "pack")


def make_unpack(fields: list[Field], frame_type: type) -> Callable[[int], Any]:
    """``unpack(w) -> frame``; raises KeyError / OutOfRangeError for undecodable values."""
    items = ", ".join(
        value_expr(f, i, f"(w >> {f.shift} & {f.mask:#x})") for i, f in enumerate(fields)
    )
    ns = _namespace(fields, frame_type)
    body = f"    return _new(_cls, ({items},))\n"
    return _compile(f"def unpack({_signature('w', ns, body)}):\n{body}", ns, "unpack")


def make_quantise(field: Field) -> Callable[[Any], Any]:
    """``quantise(value)``: the value as a receiver decodes it after encoding."""
    raw = f"({raw_expr(field, 0, 'v')} & {field.mask:#x})"
    ns = _namespace([field], None)
    body = f"    return {value_expr(field, 0, raw)}\n"
    return _compile(f"def quantise({_signature('v', ns, body)}):\n{body}", ns, "quantise")
