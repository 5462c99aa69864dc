"""Reading one TOML table of a fleet file: typed fields, each error one line naming the file
and the field (``<file>: <table>.<key>: <what is wrong>``), unknown keys refused.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from covernet import geometry
from fleet.errors import FleetFileError


class Table:
    """Reads one TOML table, naming fields in errors and rejecting unknown keys.

    Args:
        path: the fleet file (named in every error).
        prefix: the table's dotted name, e.g. ``mission.separation``.
        data: the parsed table (None: an empty one).
    """

    def __init__(self, path: Path, prefix: str, data: Any) -> None:
        self.path = path
        self.prefix = prefix
        if data is None:
            data = {}
        if not isinstance(data, dict):
            self.fail(None, "must be a table")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def where(self, key: str | None) -> str:
        """The dotted name of ``key`` (None: of the table)."""
        return f"{self.prefix}.{key}" if key else self.prefix

    def fail(self, key: str | None, message: str) -> None:
        """Raise :class:`FleetFileError` ``<file>: <table>.<key>: <message>``."""
        raise FleetFileError(f"{self.path}: {self.where(key)}: {message}")

    def has(self, key: str) -> bool:
        """Whether the file gives ``key``."""
        return key in self.data

    def get(self, key: str, default: Any = ..., kind: str = "any") -> Any:
        """The value of ``key``, checked to be of ``kind`` (``str``, ``int``, ``float`` (finite),
        ``list``, ``table`` or ``any``); ``default`` when absent (none given: required)."""
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                self.fail(key, "is required")
            return default
        value = self.data[key]
        checks = {
            "str": lambda v: isinstance(v, str),
            "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
            "float": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
            "list": lambda v: isinstance(v, list),
            "table": lambda v: isinstance(v, dict),
            "any": lambda v: True,
        }
        names = {
            "str": "a string",
            "int": "a whole number",
            "float": "a finite number",
            "list": "a list",
            "table": "a table",
        }
        if not checks[kind](value):
            self.fail(key, f"must be {names[kind]} (got {value!r})")
        return value

    def positive(self, key: str, default: Any = ...) -> float:
        """A finite number > 0."""
        value = self.get(key, default, "float")
        if not value > 0:
            self.fail(key, f"must be > 0 (got {value!r})")
        return float(value)

    def points(self, key: str, dims: tuple[int, ...], default: Any = ...) -> np.ndarray:
        """``(K, d)`` points with ``d`` in ``dims``, finite, within the map's range (metres)."""
        value = self.get(key, default, "list")
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            self.fail(key, "must be a list of [x, y] or [x, y, z] points")
        if arr.ndim != 2 or arr.shape[1] not in dims or not np.isfinite(arr).all():
            self.fail(key, f"must be a list of points with {' or '.join(map(str, dims))} finite coordinates")
        if np.abs(arr).max(initial=0.0) > geometry.MAX_COORD_M:
            self.fail(key, f"coordinates must lie within {geometry.MAX_COORD_M:g} m of the map's origin")
        return arr

    def point(self, key: str, dim: int, default: Any = ...) -> np.ndarray:
        """One ``(dim,)`` point, finite, within the map's range (metres)."""
        value = self.get(key, default, "list")
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            self.fail(key, f"must be a point of {dim} numbers")
        if arr.shape != (dim,) or not np.isfinite(arr).all():
            self.fail(key, f"must be a point of {dim} finite numbers (got {value!r})")
        if np.abs(arr).max() > geometry.MAX_COORD_M:
            self.fail(key, f"coordinates must lie within {geometry.MAX_COORD_M:g} m of the map's origin")
        return arr

    def finish(self) -> None:
        """Refuse a key no reader asked for (the first, alphabetically)."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            self.fail(unknown[0], "is not a known field")
