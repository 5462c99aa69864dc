"""Message codecs for Zenoh payloads, in one place.

Small messages are JSON objects (readable by any client), each defined once as a ``msgspec``
Struct: it validates types and bounds as it decodes, and generates the JSON schema the flight
log carries (:func:`json_schema`). Target lists, which can hold many thousands of points, are a
little binary block. Every decoder raises :class:`CodecError` on anything invalid, naming the
field: a hostile or malformed payload never reaches the callers as a wrong value.

World sensor (``world/targets`` queryable):

* query payload, JSON: ``{"zone": [[x, y], ...], "margin_m": 0.0}`` — the zone's ``n + 1``
  vertices in the map frame (``[x, y]`` for a polygon mission, ``[x, y, z]`` for a polyhedron);
  ``margin_m`` widens the zone (each face moved outwards by that distance).
* reply payload, binary, little-endian: magic ``b"CNTG"``, version ``u8`` (1), flags ``u8``
  (bit 0: the targets are regenerated because the zone holds none), two reserved bytes,
  ``u32`` count, then ``count`` rows of four ``f64``: ``x, y, z, intensity``.
"""

from __future__ import annotations

import struct
from dataclasses import asdict, dataclass, fields, replace
from typing import Annotated, Any, Literal

import msgspec
import numpy as np

from covernet import geometry
from covernet.separation import SeparationParams
from fleet.errors import FleetError
from fleet.ids import MAX_AGENT_ID
from fleet.states import BridgeStatus, MissionPhase, ZoneState

#: Largest payload a decoder accepts, bytes (a 10^6-target answer is 32 MB).
MAX_PAYLOAD = 64 * 1024 * 1024
#: A zone query is a few vertices: anything larger is refused before it is parsed.
MAX_QUERY_BYTES = 4096
#: Largest coordinate magnitude accepted anywhere, metres: well past any real mission.
MAX_COORD_M = geometry.MAX_COORD_M

TARGETS_MAGIC = b"CNTG"
TARGETS_VERSION = 1
_TARGETS_HEADER = struct.Struct("<4sBBHI")


class CodecError(FleetError):
    """A payload that does not decode to a valid message."""


#: A coordinate anywhere on the wire, metres (m/s for a velocity).
Coord = Annotated[float, msgspec.Meta(ge=-MAX_COORD_M, le=MAX_COORD_M)]
Vec3 = tuple[Coord, Coord, Coord]
AgentId = Annotated[int, msgspec.Meta(ge=1, le=MAX_AGENT_ID)]
Count = Annotated[int, msgspec.Meta(ge=0, lt=2**53)]
SimTime = Annotated[float, msgspec.Meta(ge=-1e10, le=1e10)]


def _numpy_scalar(obj: Any) -> Any:
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    raise NotImplementedError(f"cannot encode {type(obj).__name__}")


#: The one JSON encoder of the fleet's messages (numpy scalars become plain numbers).
ENCODER = msgspec.json.Encoder(enc_hook=_numpy_scalar)


def _decode_struct(decoder: msgspec.json.Decoder, payload: bytes) -> Any:
    if len(payload) > MAX_PAYLOAD:
        raise CodecError(f"payload of {len(payload)} bytes is too large")
    try:
        return decoder.decode(payload)
    except msgspec.ValidationError as exc:
        raise CodecError(str(exc)) from None
    except msgspec.DecodeError as exc:
        raise CodecError(f"not JSON: {str(exc)[:120]}") from None


def _check_id(agent_id: int, expected_id: int | None) -> None:
    if expected_id is not None and agent_id != expected_id:
        raise CodecError(f"id: {agent_id} published on agent {expected_id}'s key")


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
        wire = _decode_struct(_ZONE_QUERY, payload)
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


# ------------------------------------------------------------------------------------ mission

MISSION_FORMAT = "covernet.mission/1"
#: Vehicles one proximity report may hold.
MAX_NEARBY = 1024
PHASES = tuple(MissionPhase)
#: The ranges (inclusive) of the mission's rates and times, in the fleet file and on the wire:
#: a bridge sleeps 1/rate between ticks and scales every wait by the time scale.
SETPOINT_RATE_HZ_RANGE = (1.0, 100.0)
TIME_SCALE_RANGE = (0.01, 100.0)
STALE_AFTER_S_RANGE = (0.01, 3600.0)
#: The zone centroid's forms (the fleet file's ``mission.centroid``).
CENTROID_FORMS = ("weighted", "count")
#: What bridges in coverage do when the ground station vanishes (the fleet file's
#: ``mission.on_gcs_loss``).
GCS_LOSS_POLICIES = ("continue", "hold")


@dataclass(frozen=True)
class AgentSpec:
    """What one agent's bridge is told: its role, its in-neighbours (followers) or its fixed
    target (leaders, map frame), and its vehicle's MAVLink system id."""

    agent_id: int
    role: str
    in_neighbours: tuple[int, ...] = ()
    target: tuple[float, float, float] | None = None
    system_id: int = 0


@dataclass(frozen=True)
class Mission:
    """The mission as the gcs publishes it to the fleet (``covernet/<fleet>/mission``).

    It carries the network and the leaders' targets, never a follower's desired position: no
    agent uses Algorithm 1. ``version`` changes with the geometry, ``phase`` with operations.

    Attributes:
        fleet: the fleet's name.
        version: increases with every new geometry.
        phase: ``standby`` (fly nothing), ``coverage`` (run the law), ``hold`` (hold the last
            setpoint), ``land`` / ``rtl`` (stop streaming; the gcs commands the vehicles).
        dim: 2 or 3.
        altitude_m: the mission altitude.
        epsilon: weight lower bound.
        setpoint_rate_hz: decisions and setpoints per simulated second.
        time_scale: simulated seconds per wall second (the sitl's speed factor; 1 for real).
        sensor_margin_m: how far zone queries widen the zone (a cache against re-querying).
        stale_after_s: a neighbour state older than this (simulated seconds) is stale.
        agents: every agent's spec, by id.
        on_gcs_loss: ``"continue"`` covering or ``"hold"`` position while no ground station is
            alive (one of GCS_LOSS_POLICIES).
        separation: how bridges keep their vehicles apart, from what the proximity sensor
            (``world/nearby/<id>``) reports; None: the paper's law as written.
        centroid: the zone centroid's form, ``"weighted"`` or ``"count"`` (the plan's).
    """

    fleet: str
    version: int
    phase: str
    dim: int
    altitude_m: float
    epsilon: float
    setpoint_rate_hz: float
    time_scale: float
    sensor_margin_m: float
    stale_after_s: float
    agents: dict[int, AgentSpec]
    separation: SeparationParams | None = None
    on_gcs_loss: str = "continue"
    centroid: str = "weighted"

    def encode(self) -> bytes:
        agents = {
            a.agent_id: _AgentWire(a.role, a.system_id, list(a.in_neighbours), a.target)
            for a in self.agents.values()
        }
        sep = None if self.separation is None else _SeparationWire(**asdict(self.separation))
        wire = MissionWire(
            format=MISSION_FORMAT,
            fleet=self.fleet,
            version=self.version,
            phase=self.phase,
            dim=self.dim,
            altitude_m=self.altitude_m,
            epsilon=self.epsilon,
            setpoint_rate_hz=self.setpoint_rate_hz,
            time_scale=self.time_scale,
            sensor_margin_m=self.sensor_margin_m,
            stale_after_s=self.stale_after_s,
            agents=agents,
            separation=sep,
            on_gcs_loss=None if self.on_gcs_loss == "continue" else self.on_gcs_loss,
            centroid=None if self.centroid == "weighted" else self.centroid,
        )
        return ENCODER.encode(wire)

    @staticmethod
    def decode(payload: bytes) -> Mission:
        wire: MissionWire = _decode_struct(_MISSION, payload)
        agents: dict[int, AgentSpec] = {}
        for the_id, entry in wire.agents.items():
            if entry.role == "follower" and len(entry.in_neighbours) != wire.dim + 1:
                raise CodecError(f"agents.{the_id}: a follower has {wire.dim + 1} in-neighbours")
            if entry.role != "follower" and entry.target is None:
                raise CodecError(f"agents.{the_id}: a leader needs a target")
            agents[the_id] = AgentSpec(
                the_id, entry.role, tuple(entry.in_neighbours), entry.target, entry.system_id
            )
        for a in agents.values():
            for j in a.in_neighbours:
                if j not in agents:
                    raise CodecError(f"agents.{a.agent_id}: in-neighbour {j} is not in the mission")
        separation = None
        if wire.separation is not None:
            try:
                separation = SeparationParams(**msgspec.structs.asdict(wire.separation))
            except ValueError as exc:
                raise CodecError(str(exc)) from None
        return Mission(
            fleet=wire.fleet,
            version=wire.version,
            phase=wire.phase,
            dim=wire.dim,
            altitude_m=wire.altitude_m,
            epsilon=wire.epsilon,
            setpoint_rate_hz=wire.setpoint_rate_hz,
            time_scale=wire.time_scale,
            sensor_margin_m=wire.sensor_margin_m,
            stale_after_s=wire.stale_after_s,
            agents=agents,
            separation=separation,
            on_gcs_loss=wire.on_gcs_loss or "continue",
            centroid=wire.centroid or "weighted",
        )

    def with_phase(self, phase: str) -> Mission:
        if phase not in PHASES:
            raise ValueError(f"phase must be one of {PHASES}")
        return replace(self, phase=phase)


def _bounded(bounds: tuple[float, float]) -> Any:
    return Annotated[float, msgspec.Meta(ge=bounds[0], le=bounds[1])]


class _AgentWire(msgspec.Struct, frozen=True, omit_defaults=True):
    """One agent of a mission as it travels (its id is its key)."""

    role: Literal["boundary", "core", "follower"]
    system_id: Annotated[int, msgspec.Meta(ge=0, le=255)] = 0
    in_neighbours: list[AgentId] = []
    target: Vec3 | None = None


#: The separation as it travels: every field of SeparationParams, within 1000; a field a sender
#: does not know yet takes its default (a mission from an older gcs).
_SeparationWire = msgspec.defstruct(
    "_SeparationWire",
    [(f.name, _bounded((-1000.0, 1000.0)), f.default) for f in fields(SeparationParams)],
    frozen=True,
)


class MissionWire(msgspec.Struct, frozen=True, kw_only=True, omit_defaults=True):
    """The mission as it travels (:class:`Mission`); the policies are left out at their
    defaults."""

    format: Literal[MISSION_FORMAT]
    fleet: Annotated[str, msgspec.Meta(min_length=1)]
    version: Annotated[int, msgspec.Meta(ge=0, lt=2**53)]
    phase: MissionPhase
    dim: Literal[2, 3]
    altitude_m: Coord
    epsilon: _bounded((-0.5, 0.5))
    setpoint_rate_hz: _bounded(SETPOINT_RATE_HZ_RANGE)
    time_scale: _bounded(TIME_SCALE_RANGE)
    sensor_margin_m: Coord = 0.0
    stale_after_s: _bounded(STALE_AFTER_S_RANGE)
    agents: Annotated[dict[AgentId, _AgentWire], msgspec.Meta(min_length=1, max_length=200_000)]
    separation: _SeparationWire | None = None
    on_gcs_loss: Literal[GCS_LOSS_POLICIES] | None = None
    centroid: Literal[CENTROID_FORMS] | None = None


_MISSION = msgspec.json.Decoder(MissionWire)


# -------------------------------------------------------------------------------- agent state


class AgentState(msgspec.Struct, frozen=True):
    """An agent's state (``agent/<id>/state``): position and velocity in the map frame.

    Attributes:
        agent_id: the agent.
        version: the mission version the bridge runs.
        sim_time_s: the vehicle's clock (``time_boot_ms``) when the position was measured.
        wall_time_s: the bridge's wall clock (Unix seconds) when it published.
        pos_m, vel_m_s: map frame.
        status: the bridge's state.
        rejected: inputs the bridge has refused so far (malformed or hostile Zenoh payloads
            of its process, bad MAVLink datagrams on its vehicle link).
    """

    agent_id: AgentId = msgspec.field(name="id")
    version: Annotated[int, msgspec.Meta(ge=0, lt=2**53)] = msgspec.field(name="v")
    sim_time_s: SimTime = msgspec.field(name="t")
    wall_time_s: Annotated[float, msgspec.Meta(ge=-1e11, le=1e11)] = msgspec.field(name="wall")
    pos_m: Vec3 = msgspec.field(name="pos")
    vel_m_s: Vec3 = msgspec.field(name="vel")
    status: BridgeStatus
    rejected: Count = msgspec.field(default=0, name="rej")

    def encode(self) -> bytes:
        return ENCODER.encode(self)

    @staticmethod
    def decode(payload: bytes, expected_id: int | None = None) -> AgentState:
        """The state in ``payload``; with ``expected_id`` (the id in the key it came on), one
        that names another agent is refused: a bridge may speak only for itself."""
        state = _decode_struct(_AGENT_STATE, payload)
        _check_id(state.agent_id, expected_id)
        return state


class Coverage(msgspec.Struct, frozen=True):
    """A follower's (or leader's) coverage report (``agent/<id>/coverage``).

    Attributes:
        agent_id: the agent.
        sim_time_s: its vehicle clock at the decision.
        weights: in-neighbour id -> weight (empty for leaders).
        zone_count: targets seen inside the zone.
        zone_state: the zone's state (``leader`` for a leader).
        setpoint_m: the setpoint sent, map frame.
        status: the bridge's state (as in :class:`AgentState`).
        latency_ms: from the newest neighbour state used to the setpoint sent (wall clock).
        setpoints_sent: setpoints the bridge has sent its vehicle so far (a reader of these
            reports, sent only every few ticks, gets the setpoint rate from it).
    """

    agent_id: AgentId = msgspec.field(name="id")
    sim_time_s: SimTime = msgspec.field(name="t")
    weights: Annotated[dict[AgentId, Coord], msgspec.Meta(max_length=8)]
    zone_count: Count
    zone_state: ZoneState
    setpoint_m: Vec3 = msgspec.field(name="setpoint")
    status: BridgeStatus
    latency_ms: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)] = 0.0
    setpoints_sent: Count = msgspec.field(default=0, name="sent")

    def encode(self) -> bytes:
        return ENCODER.encode(self)

    @staticmethod
    def decode(payload: bytes, expected_id: int | None = None) -> Coverage:
        """The report in ``payload``; with ``expected_id``, one that names another agent is
        refused."""
        report = _decode_struct(_COVERAGE, payload)
        _check_id(report.agent_id, expected_id)
        return report


_AGENT_STATE = msgspec.json.Decoder(AgentState)
_COVERAGE = msgspec.json.Decoder(Coverage)


# ----------------------------------------------------------------------------- proximity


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
        wire = _decode_struct(_NEARBY, payload)
        _check_id(wire.agent_id, expected_id)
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
