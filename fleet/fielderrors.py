"""A ``msgspec.ValidationError`` as one line naming the field: ``$.mission.separation.min_m``
becomes ``mission.separation.min_m: must be > 0 and <= 1000 m (got -1.0)``.

The wording comes from the failing field's type (its bounds, choices, an ``error`` or ``bounds``
message in its ``Meta.extra``) and its value, so each field's message is defined with it.
"""

from __future__ import annotations

import functools
import re
import reprlib
from typing import Any

import msgspec
import msgspec.inspect as mi

#: msgspec's names of a value's kind, as the fleet file's user reads them.
_KINDS = {
    "int": "a whole number",
    "float": "a number",
    "str": "a string",
    "bool": "true or false",
    "array": "a list",
    "object": "a table",
}
#: A field's unit, from the end of its name (longest first).
_UNITS = (("_m_s2", " m/s^2"), ("_m_s", " m/s"), ("_hz", " Hz"), ("_deg", " deg"), ("_m", " m"), ("_s", " s"))
_MESSAGE = re.compile(r"^(?P<what>.*?)(?: - at `(?P<path>\$[^`]*)`)?$", re.DOTALL)
_STEP = re.compile(r"\.([A-Za-z0-9_]+)|\[(\d+)\]")
_BOUND = re.compile(r"^Expected `\w+` (>=|>|<=|<) ")
_TYPE = re.compile(r"^Expected `(?P<want>[^`]*)`, got `\w+`$")
_LENGTH = re.compile(r"^Expected `(?P<want>\w+)` of length (?P<rest>.*)$")
_PLAIN_KEY = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_REPR = reprlib.Repr()  # a hostile value is shown short, at most 3 levels deep
_REPR.maxstring = _REPR.maxother = 48
_REPR.maxlist, _REPR.maxdict, _REPR.maxlevel = 6, 4, 3
_MISSING = object()


def describe(
    exc: msgspec.ValidationError, root: type, raw: Any, refused: dict[str, str] | None = None
) -> str:
    """``<field>: <what is wrong>`` for ``exc``, raised converting ``raw`` to the Struct ``root``.

    Args:
        refused: messages for keys that are refused on purpose, by dotted name (an unknown key
            is otherwise "is not a known field").
    """
    match = _MESSAGE.match(str(exc))
    what = match.group("what") if match else str(exc)
    steps = _steps(match.group("path") if match else None)
    walk = _walk(mi.type_info(root), raw, steps)
    name, node, value, extras = walk["name"], walk["node"], walk["value"], walk["extras"]
    if what.startswith(("Object missing required field", "Object contains unknown field")):
        return _key_problem(what, name, node, value, refused or {})
    kind = "bounds" if _BOUND.match(what) else "error"
    message = next(
        (x.get(kind) or x.get("error") for x in reversed(extras) if kind in x or "error" in x), None
    )
    if message is None:
        message = _generic(what, name, node, kind)
    got = f" (got {_REPR.repr(value)}{walk['at']})" if value is not _MISSING else ""
    return f"{name or 'fleet file'}: {message}{got}"


def _steps(path: str | None) -> list[str | int]:
    steps: list[str | int] = []
    for key, index in _STEP.findall((path or "$")[1:]):
        steps.append(key if key else int(index))
    return steps


@functools.singledispatch
def _unwrap(node: Any, value: Any, extras: list[dict[str, str]]) -> Any:
    """``node`` without its Metadata (whose ``extra`` goes to ``extras``), and of a union the
    member that ``value`` is meant for."""
    return node


@_unwrap.register
def _(node: mi.Metadata, value: Any, extras: list[dict[str, str]]) -> Any:
    if node.extra:
        extras.append(node.extra)
    return _unwrap(node.type, value, extras)


@_unwrap.register
def _(node: mi.UnionType, value: Any, extras: list[dict[str, str]]) -> Any:
    members = [t for t in node.types if not isinstance(t, mi.NoneType)]
    for t in members:
        if _fits(t, value):
            return _unwrap(t, value, extras)
    return _unwrap(members[0], value, extras) if len(members) == 1 else node


def _fits(node: Any, value: Any) -> bool:
    inner = node.type if isinstance(node, mi.Metadata) else node
    if isinstance(value, bool):
        return isinstance(inner, mi.BoolType)
    if isinstance(value, int):
        return isinstance(inner, (mi.IntType, mi.FloatType))
    if isinstance(value, float):
        return isinstance(inner, mi.FloatType)
    if isinstance(value, str):
        return isinstance(inner, (mi.StrType, mi.LiteralType))
    if isinstance(value, list):
        return isinstance(inner, (mi.ListType, mi.TupleType))
    if isinstance(value, dict):
        return isinstance(inner, (mi.StructType, mi.DictType))
    return False


def _walk(node: Any, raw: Any, steps: list[str | int]) -> dict[str, Any]:
    """Follow ``steps`` down the type ``node`` and the value ``raw``: the field's dotted name
    (indices only into lists of tables; those into lists of values go to ``at``), its type,
    its value and the ``Meta.extra`` met on the way."""
    extras: list[dict[str, str]] = []
    name, at, value = "", "", raw
    node = _unwrap(node, value, extras)
    for step in steps:
        value = _child(value, step)
        if isinstance(step, str):
            field = next((f for f in getattr(node, "fields", ()) if f.encode_name == step), None)
            node = _unwrap(field.type, value, extras) if field is not None else None
            name = f"{name}.{step}" if name else step
        else:
            if isinstance(node, mi.ListType):
                item = node.item_type
            elif isinstance(node, mi.TupleType) and step < len(node.item_types):
                item = node.item_types[step]
            else:
                item = None
            node = _unwrap(item, value, extras) if item is not None else None
            if isinstance(node, mi.StructType) and not at:
                name = f"{name}[{step}]"
            else:
                at += f"[{step}]"
    return {"name": name, "node": node, "value": value, "extras": extras, "at": f" at {at}" if at else ""}


def _child(value: Any, step: str | int) -> Any:
    if isinstance(step, str):
        return value.get(step, _MISSING) if isinstance(value, dict) else _MISSING
    return value[step] if isinstance(value, list) and step < len(value) else _MISSING


def _key_problem(what: str, name: str, node: Any, table: Any, refused: dict[str, str]) -> str:
    """A required key missing from, or an unknown key in, the table ``table`` at ``name``."""
    fields = getattr(node, "fields", ())
    known = {f.encode_name for f in fields}
    given = table if isinstance(table, dict) else {}
    if what.startswith("Object missing"):
        key = next((f.encode_name for f in fields if f.required and f.encode_name not in given), "?")
        return f"{name}.{key}: is required" if name else f"{key}: is required"
    key = next((k for k in given if k not in known), "?")
    shown = key if _PLAIN_KEY.match(key) else _REPR.repr(key)
    where = f"{name}.{shown}" if name else shown
    reason = refused.get(where, "is not a known field" if name else "is not a known table")
    return f"{where}: {reason}"


def _generic(what: str, name: str, node: Any, kind: str) -> str:
    """The message of a field whose type gives none of its own."""
    if kind == "bounds" and node is not None:
        return f"must {_range(node)}{_unit(name)}"
    if isinstance(node, mi.LiteralType):
        choices = [repr(v) for v in node.values]
        return "must be " + (
            " or ".join(choices) if len(choices) < 3 else ", ".join(choices[:-1]) + " or " + choices[-1]
        )
    typed = _TYPE.match(what)
    if typed:
        wanted = [w for w in typed.group("want").split(" | ") if w != "null"]  # TOML has no null
        return "must be " + " or ".join(_KINDS.get(w, w) for w in wanted)
    length = _LENGTH.match(what)
    if length:
        return f"must be {_KINDS.get(length.group('want'), length.group('want'))} of length {length.group('rest')}"
    return what.replace("`", "")


def _range(node: Any) -> str:
    low = ("ge", ">="), ("gt", ">")
    high = ("le", "<="), ("lt", "<")
    lo = next(((op, getattr(node, a)) for a, op in low if getattr(node, a, None) is not None), None)
    hi = next(((op, getattr(node, a)) for a, op in high if getattr(node, a, None) is not None), None)
    if lo and hi and lo[0] == ">=" and hi[0] == "<=":
        return f"lie in {_num(lo[1])}..{_num(hi[1])}"
    parts = [f"{pair[0]} {_num(pair[1])}" for pair in (lo, hi) if pair]
    return "be " + " and ".join(parts) if parts else "be in range"


def _num(bound: float) -> str:
    return str(bound) if isinstance(bound, int) else f"{bound:g}"


def _unit(name: str) -> str:
    return next((unit for suffix, unit in _UNITS if name.endswith(suffix)), "")
