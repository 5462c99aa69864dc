"""The sensors' payloads: the world sensor's zone query and target list, and the proximity
sensor's reading.

World sensor (``world/targets`` queryable):

* query payload, JSON: ``{"zone": [[x, y], ...], "margin_m": 0.0}`` — the zone's ``n + 1``
  vertices in the map frame (``[x, y]`` for a polygon mission, ``[x, y, z]`` for a polyhedron);
  ``margin_m`` widens the zone (each face moved outwards by that distance).
* reply payload, binary, little-endian: magic ``b"CNTG"``, version ``u8`` (1), flags ``u8``
  (bit 0: the targets are regenerated because the zone holds none), two reserved bytes,
  ``u32`` count, then ``count`` rows of four ``f64``: ``x, y, z, intensity``.

Proximity sensor (``world/nearby/<id>``): JSON, the vehicles near one agent (:class:`Nearby`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Annotated

import msgspec
import numpy as np

from covernet import geometry
from fleet.codecbase import (
    ENCODER,
    MAX_COORD_M,
    MAX_PAYLOAD,
    AgentId,
    CodecError,
    Coord,
    SimTime,
    check_id,
    decode_struct,
)
from fleet.ids import MAX_AGENT_ID

#: A zone query is a few vertices: anything larger is refused before it is parsed.
MAX_QUERY_BYTES = 4096
#: Vehicles one proximity report may hold.
MAX_NEARBY = 1024

TARGETS_MAGIC = b"CNTG"
TARGETS_VERSION = 1
_TARGETS_HEADER = struct.Struct("<4sBBHI")


class _ZoneQueryWire(msgspec.Struct, frozen=True, omit_defaults=True):
    """A zone query as it travels (:class:`ZoneQuery`)."""

    zone: Annotated[
        list[Annotated[list[Coord], msgspec.Meta(min_length=2, max_length=3)]], msgspec.Meta(min_length=1)
    ]
    margin_m: Annotated[float, msgspec.Meta(ge=0.0, le=MAX_COORD_M)] = 0.0
    regenerate: bool = False


_ZONE_QUERY = msgspec.json.Decoder(_ZoneQueryWire)


@dataclass(frozen=True)
class ZoneQuery:
    """A sensor query: which targets lie in this zone?

    Attributes:
        zone: ``(n+1, n)`` vertices, map frame, metres.
        margin_m: how far to widen the zone, metres (>= 0).
        regenerate: answer the zone's regenerated targets, whatever it holds (a follower whose
            zone counts under one target's worth blends them in); the margin is then unused.
    """

    zone: np.ndarray
    margin_m: float = 0.0
    regenerate: bool = False

    def encode(self) -> bytes:
        return ENCODER.encode(
            _ZoneQueryWire(np.asarray(self.zone, float).tolist(), float(self.margin_m), self.regenerate)
        )

    @staticmethod
    def decode(payload: bytes) -> ZoneQuery:
        if len(payload) > MAX_QUERY_BYTES:
            raise CodecError(f"zone query of {len(payload)} bytes (at most {MAX_QUERY_BYTES})")
        wire = decode_struct(_ZONE_QUERY, payload)
        dims = {len(v) for v in wire.zone}
        if len(dims) != 1:
            raise CodecError("zone: points of mixed dimension")
        zone = np.array(wire.zone, dtype=float)
        if len(zone) != zone.shape[1] + 1:
            raise CodecError(
                f"zone: a {zone.shape[1]}-D zone has {zone.shape[1] + 1} vertices, got {len(zone)}"
            )
        return ZoneQuery(zone, wire.margin_m, wire.regenerate)

    def widened(self) -> np.ndarray:
        """The region a sensor answers: the zone with every face moved ``margin_m`` outwards
        (a sliver's sharp vertices capped, see :func:`covernet.geometry.widen_simplex`)."""
        return geometry.widen_simplex(self.zone, self.margin_m)


@dataclass(frozen=True)
class ZoneTargets:
    """A sensor answer.

    Attributes:
        positions: ``(K, 3)`` map frame, metres.
        intensity: ``(K,)`` in (0, 1].
        regenerated: these are the zone's regenerated stand-ins (it held no target, or they
            were asked for).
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


@dataclass(frozen=True)
class Nearby:
    """What an agent's proximity sensor reports (``world/nearby/<id>``): the other vehicles
    that can matter to it (:func:`covernet.separation.report_radius_m`), map frame, each with
    the agent id it broadcasts (as ADS-B and Remote ID do).

    Attributes:
        agent_id: whose sensor.
        sim_time_s: the simulation clock of the reading.
        pos_m, vel_m_s: ``(M, 3)`` positions and velocities of the vehicles seen.
        ids: ``(M,)`` their agent ids (0 where a reading carried none).
    """

    agent_id: int
    sim_time_s: float
    pos_m: np.ndarray
    vel_m_s: np.ndarray
    ids: np.ndarray | None = None

    def encode(self) -> bytes:
        rows = np.hstack(
            [np.asarray(self.pos_m, float).reshape(-1, 3), np.asarray(self.vel_m_s, float).reshape(-1, 3)]
        )
        ids = None if self.ids is None else np.asarray(self.ids, dtype=np.int64).tolist()
        return ENCODER.encode(_NearbyWire(self.agent_id, self.sim_time_s, rows.round(3).tolist(), ids))

    @staticmethod
    def decode(payload: bytes, expected_id: int | None = None) -> Nearby:
        wire = decode_struct(_NEARBY, payload)
        check_id(wire.agent_id, expected_id)
        rows = np.array(wire.vehicles, dtype=float).reshape(-1, 6)
        ids = None
        if wire.ids is not None:
            if len(wire.ids) != len(rows):
                raise CodecError("ids: one agent id per vehicle")
            ids = np.array(wire.ids, dtype=np.int64)
        return Nearby(wire.agent_id, wire.sim_time_s, rows[:, :3], rows[:, 3:], ids)


class _NearbyWire(msgspec.Struct, frozen=True, omit_defaults=True):
    """A proximity report as it travels (:class:`Nearby`): one row of position and velocity
    per vehicle seen, and their ids."""

    agent_id: AgentId = msgspec.field(name="id")
    sim_time_s: SimTime = msgspec.field(name="t")
    vehicles: Annotated[
        list[tuple[Coord, Coord, Coord, Coord, Coord, Coord]], msgspec.Meta(max_length=MAX_NEARBY)
    ]
    ids: list[Annotated[int, msgspec.Meta(ge=0, le=MAX_AGENT_ID)]] | None = None


_NEARBY = msgspec.json.Decoder(_NearbyWire)
