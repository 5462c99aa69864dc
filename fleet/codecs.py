"""Message codecs for Zenoh payloads, in one place.

Small messages are JSON objects (readable by any client); target lists, which can hold many
thousands of points, are a little binary block. Every decoder validates what it reads (types,
finiteness, sizes) and raises :class:`CodecError` on anything else: a hostile or malformed
payload never reaches the callers as a wrong value.

World sensor (``world/targets`` queryable):

* query payload, JSON: ``{"zone": [[x, y], ...], "margin_m": 0.0}`` — the zone's ``n + 1``
  vertices in the map frame (``[x, y]`` for a polygon mission, ``[x, y, z]`` for a polyhedron);
  ``margin_m`` widens the zone (each vertex moved away from the centroid by that distance).
* reply payload, binary, little-endian: magic ``b"CNTG"``, version ``u8`` (1), flags ``u8``
  (bit 0: the targets are regenerated because the zone holds none), two reserved bytes,
  ``u32`` count, then ``count`` rows of four ``f64``: ``x, y, z, intensity``.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from fleet.errors import FleetError

#: Largest payload a decoder accepts, bytes (a 10^6-target answer is 32 MB).
MAX_PAYLOAD = 64 * 1024 * 1024
#: Largest coordinate magnitude accepted anywhere, metres: well past any real mission.
MAX_COORD_M = 1.0e6

TARGETS_MAGIC = b"CNTG"
TARGETS_VERSION = 1
_TARGETS_HEADER = struct.Struct("<4sBBHI")


class CodecError(FleetError):
    """A payload that does not decode to a valid message."""


def _json(payload: bytes) -> dict[str, Any]:
    if len(payload) > MAX_PAYLOAD:
        raise CodecError(f"payload of {len(payload)} bytes is too large")
    try:
        doc = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise CodecError(f"not JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise CodecError("not a JSON object")
    return doc


def _number(doc: dict[str, Any], key: str, default: float | None = None, limit: float = MAX_COORD_M) -> float:
    value = doc.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CodecError(f"{key}: not a number")
    value = float(value)
    if not math.isfinite(value) or abs(value) > limit:
        raise CodecError(f"{key}: {value} is not a finite number within {limit:g}")
    return value


def _points(value: Any, key: str, dims: tuple[int, ...], count: int | None = None) -> np.ndarray:
    if not isinstance(value, list) or not value or len(value) > 1_000_000:
        raise CodecError(f"{key}: not a list of points")
    rows = []
    for row in value:
        if not isinstance(row, list) or len(row) not in dims:
            raise CodecError(f"{key}: each point is a list of {' or '.join(map(str, dims))} numbers")
        for c in row:
            if isinstance(c, bool) or not isinstance(c, (int, float)):
                raise CodecError(f"{key}: coordinates must be numbers")
        rows.append(row)
    arr = np.array(rows, dtype=float)
    if arr.ndim != 2:
        raise CodecError(f"{key}: points of mixed dimension")
    if not np.isfinite(arr).all() or np.abs(arr).max() > MAX_COORD_M:
        raise CodecError(f"{key}: coordinates must be finite and within {MAX_COORD_M:g} m")
    if count is not None and len(arr) != count:
        raise CodecError(f"{key}: expected {count} points, got {len(arr)}")
    return arr


@dataclass(frozen=True)
class ZoneQuery:
    """A sensor query: which targets lie in this zone?

    Attributes:
        zone: ``(n+1, n)`` vertices, map frame, metres.
        margin_m: how far to widen the zone, metres (>= 0).
    """

    zone: np.ndarray
    margin_m: float = 0.0

    def encode(self) -> bytes:
        return json.dumps(
            {"zone": np.asarray(self.zone, float).tolist(), "margin_m": float(self.margin_m)}
        ).encode()

    @staticmethod
    def decode(payload: bytes) -> ZoneQuery:
        doc = _json(payload)
        zone = _points(doc.get("zone"), "zone", (2, 3))
        if len(zone) != zone.shape[1] + 1:
            raise CodecError(
                f"zone: a {zone.shape[1]}-D zone has {zone.shape[1] + 1} vertices, got {len(zone)}"
            )
        margin = _number(doc, "margin_m", 0.0)
        if margin < 0:
            raise CodecError("margin_m: must be >= 0")
        return ZoneQuery(zone, margin)

    def widened(self) -> np.ndarray:
        """The zone with every vertex moved ``margin_m`` away from the vertex mean."""
        zone = np.asarray(self.zone, float)
        if self.margin_m <= 0:
            return zone
        centre = zone.mean(axis=0)
        out = zone - centre
        norm = np.linalg.norm(out, axis=1, keepdims=True)
        return centre + out * (1.0 + self.margin_m / np.where(norm > 0, norm, 1.0))


@dataclass(frozen=True)
class ZoneTargets:
    """A sensor answer.

    Attributes:
        positions: ``(K, 3)`` map frame, metres.
        intensity: ``(K,)`` in (0, 1].
        regenerated: the zone held no target; these are its regenerated stand-ins.
    """

    positions: np.ndarray
    intensity: np.ndarray
    regenerated: bool = False

    def encode(self) -> bytes:
        pos = np.asarray(self.positions, dtype="<f8").reshape(-1, 3)
        rows = np.empty((len(pos), 4), dtype="<f8")
        rows[:, :3] = pos
        rows[:, 3] = self.intensity
        header = _TARGETS_HEADER.pack(
            TARGETS_MAGIC, TARGETS_VERSION, 1 if self.regenerated else 0, 0, len(pos)
        )
        return header + rows.tobytes()

    @staticmethod
    def decode(payload: bytes) -> ZoneTargets:
        if len(payload) < _TARGETS_HEADER.size or len(payload) > MAX_PAYLOAD:
            raise CodecError("targets: payload too short or too large")
        magic, version, flags, _, count = _TARGETS_HEADER.unpack_from(payload)
        if magic != TARGETS_MAGIC or version != TARGETS_VERSION:
            raise CodecError("targets: not a covernet target list (magic or version)")
        if len(payload) != _TARGETS_HEADER.size + 32 * count:
            raise CodecError(
                f"targets: {count} rows need {_TARGETS_HEADER.size + 32 * count} bytes, got {len(payload)}"
            )
        rows = np.frombuffer(payload, dtype="<f8", offset=_TARGETS_HEADER.size).reshape(count, 4)
        if not np.isfinite(rows).all() or (count and np.abs(rows[:, :3]).max() > MAX_COORD_M):
            raise CodecError("targets: non-finite or out-of-range coordinates")
        inten = rows[:, 3]
        if (inten <= 0).any() or (inten > 1).any():
            raise CodecError("targets: intensities must lie in (0, 1]")
        return ZoneTargets(rows[:, :3].copy(), inten.copy(), bool(flags & 1))
