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
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from covernet import geometry
from covernet.separation import SeparationParams
from fleet.errors import FleetError
from fleet.ids import MAX_AGENT_ID, parse_agent_id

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


def _json(payload: bytes) -> dict[str, Any]:
    if len(payload) > MAX_PAYLOAD:
        raise CodecError(f"payload of {len(payload)} bytes is too large")
    try:
        doc = json.loads(payload)
    except (ValueError, RecursionError) as exc:  # bad JSON, bad UTF-8, a 10^6-digit number
        raise CodecError(f"not JSON: {str(exc)[:120]}") from None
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


def _vec3(value: Any, key: str) -> tuple[float, float, float]:
    """A finite 3-vector, validated in plain Python (the hot path of every state message)."""
    if not isinstance(value, list) or len(value) != 3:
        raise CodecError(f"{key}: not a list of 3 numbers")
    out = []
    for c in value:
        if (
            isinstance(c, bool)
            or not isinstance(c, (int, float))
            or not math.isfinite(c)
            or abs(c) > MAX_COORD_M
        ):
            raise CodecError(f"{key}: coordinates must be finite numbers within {MAX_COORD_M:g} m")
        out.append(float(c))
    return (out[0], out[1], out[2])


def _points(value: Any, key: str, dims: tuple[int, ...], count: int | None = None) -> np.ndarray:
    if not isinstance(value, list) or not value or len(value) > 1_000_000:
        raise CodecError(f"{key}: not a list of points")
    rows = []
    first = value[0]
    for row in value:
        if not isinstance(row, list) or len(row) not in dims:
            raise CodecError(f"{key}: each point is a list of {' or '.join(map(str, dims))} numbers")
        if len(row) != len(first):
            raise CodecError(f"{key}: points of mixed dimension")
        for c in row:
            if isinstance(c, bool) or not isinstance(c, (int, float)):
                raise CodecError(f"{key}: coordinates must be numbers")
        rows.append(row)
    arr = np.array(rows, dtype=float)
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
        regenerate: answer the zone's regenerated targets, whatever it holds (a follower whose
            zone counts under one target's worth blends them in); the margin is then unused.
    """

    zone: np.ndarray
    margin_m: float = 0.0
    regenerate: bool = False

    def encode(self) -> bytes:
        doc = {"zone": np.asarray(self.zone, float).tolist(), "margin_m": float(self.margin_m)}
        if self.regenerate:
            doc["regenerate"] = True
        return json.dumps(doc).encode()

    @staticmethod
    def decode(payload: bytes) -> ZoneQuery:
        if len(payload) > MAX_QUERY_BYTES:
            raise CodecError(f"zone query of {len(payload)} bytes (at most {MAX_QUERY_BYTES})")
        doc = _json(payload)
        zone = _points(doc.get("zone"), "zone", (2, 3))
        if len(zone) != zone.shape[1] + 1:
            raise CodecError(
                f"zone: a {zone.shape[1]}-D zone has {zone.shape[1] + 1} vertices, got {len(zone)}"
            )
        margin = _number(doc, "margin_m", 0.0)
        if margin < 0:
            raise CodecError("margin_m: must be >= 0")
        regenerate = doc.get("regenerate", False)
        if not isinstance(regenerate, bool):
            raise CodecError("regenerate: must be true or false")
        return ZoneQuery(zone, margin, regenerate)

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
PHASES = ("standby", "coverage", "hold", "land", "rtl")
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
        agents = {}
        for a in self.agents.values():
            entry: dict[str, Any] = {"role": a.role, "system_id": a.system_id}
            if a.in_neighbours:
                entry["in_neighbours"] = list(a.in_neighbours)
            if a.target is not None:
                entry["target"] = list(a.target)
            agents[str(a.agent_id)] = entry
        doc = {
            "format": MISSION_FORMAT,
            "fleet": self.fleet,
            "version": self.version,
            "phase": self.phase,
            "dim": self.dim,
            "altitude_m": self.altitude_m,
            "epsilon": self.epsilon,
            "setpoint_rate_hz": self.setpoint_rate_hz,
            "time_scale": self.time_scale,
            "sensor_margin_m": self.sensor_margin_m,
            "stale_after_s": self.stale_after_s,
            "agents": agents,
        }
        if self.separation is not None:
            doc["separation"] = asdict(self.separation)
        if self.on_gcs_loss != "continue":
            doc["on_gcs_loss"] = self.on_gcs_loss
        if self.centroid != "weighted":
            doc["centroid"] = self.centroid
        return json.dumps(doc, separators=(",", ":")).encode()

    @staticmethod
    def decode(payload: bytes) -> Mission:
        doc = _json(payload)
        if doc.get("format") != MISSION_FORMAT:
            raise CodecError(f"not a {MISSION_FORMAT} document")
        fleet = doc.get("fleet")
        if not isinstance(fleet, str) or not fleet:
            raise CodecError("fleet: not a name")
        version = doc.get("version")
        if isinstance(version, bool) or not isinstance(version, int) or version < 0:
            raise CodecError("version: not a whole number")
        phase = doc.get("phase")
        if phase not in PHASES:
            raise CodecError(f"phase: one of {', '.join(PHASES)}")
        dim = doc.get("dim")
        if dim not in (2, 3):
            raise CodecError("dim: 2 or 3")
        raw_agents = doc.get("agents")
        if not isinstance(raw_agents, dict) or not raw_agents or len(raw_agents) > 200_000:
            raise CodecError("agents: not a table of agents")
        agents: dict[int, AgentSpec] = {}
        for key, entry in raw_agents.items():
            the_id = parse_agent_id(key)
            if the_id is None or not isinstance(entry, dict):
                raise CodecError(f"agents: bad entry {key[:20]!r}")
            role = entry.get("role")
            if role not in ("boundary", "core", "follower"):
                raise CodecError(f"agents.{key}.role: boundary, core or follower")
            nbrs = entry.get("in_neighbours", [])
            if not isinstance(nbrs, list) or not all(
                isinstance(j, int) and not isinstance(j, bool) for j in nbrs
            ):
                raise CodecError(f"agents.{key}.in_neighbours: a list of agent ids")
            target = None
            if "target" in entry:
                t = _points([entry["target"]], f"agents.{key}.target", (3,))
                target = (float(t[0, 0]), float(t[0, 1]), float(t[0, 2]))
            if role == "follower" and len(nbrs) != dim + 1:
                raise CodecError(f"agents.{key}: a follower has {dim + 1} in-neighbours")
            if role != "follower" and target is None:
                raise CodecError(f"agents.{key}: a leader needs a target")
            sid = entry.get("system_id", 0)
            if isinstance(sid, bool) or not isinstance(sid, int) or not 0 <= sid <= 255:
                raise CodecError(f"agents.{key}.system_id: 0..255")
            agents[the_id] = AgentSpec(the_id, role, tuple(nbrs), target, sid)
        for a in agents.values():
            for j in a.in_neighbours:
                if j not in agents:
                    raise CodecError(f"agents.{a.agent_id}: in-neighbour {j} is not in the mission")
        return Mission(
            fleet=fleet,
            version=version,
            phase=phase,
            dim=dim,
            altitude_m=_number(doc, "altitude_m"),
            epsilon=_number(doc, "epsilon", limit=0.5),
            setpoint_rate_hz=_within(doc, "setpoint_rate_hz", SETPOINT_RATE_HZ_RANGE),
            time_scale=_within(doc, "time_scale", TIME_SCALE_RANGE),
            sensor_margin_m=_number(doc, "sensor_margin_m", 0.0),
            stale_after_s=_within(doc, "stale_after_s", STALE_AFTER_S_RANGE),
            agents=agents,
            separation=_separation(doc.get("separation")),
            on_gcs_loss=_choice(doc, "on_gcs_loss", GCS_LOSS_POLICIES, "continue"),
            centroid=_choice(doc, "centroid", CENTROID_FORMS, "weighted"),
        )

    def with_phase(self, phase: str) -> Mission:
        if phase not in PHASES:
            raise ValueError(f"phase must be one of {PHASES}")
        return replace(self, phase=phase)


def _choice(doc: dict, name: str, allowed: tuple[str, ...], default: str) -> str:
    value = doc.get(name, default)
    if value not in allowed:
        raise CodecError(f"{name}: one of {', '.join(allowed)}")
    return value


#: a field a sender does not know yet takes its default (a mission from an older gcs)
_DEFAULT_SEPARATION = asdict(SeparationParams())


def _separation(raw: Any) -> SeparationParams | None:
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise CodecError("separation: not a table")
    names = [f.name for f in fields(SeparationParams)]
    try:
        return SeparationParams(
            **{k: _number(raw, k, _DEFAULT_SEPARATION.get(k), limit=1000.0) for k in names}
        )
    except ValueError as exc:
        raise CodecError(str(exc)) from None


def _count(doc: dict[str, Any], key: str) -> int:
    value = doc.get(key, 0)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**53:
        raise CodecError(f"{key}: not a count")
    return value


def _within(doc: dict[str, Any], key: str, bounds: tuple[float, float]) -> float:
    value = _number(doc, key)
    if not bounds[0] <= value <= bounds[1]:
        raise CodecError(f"{key}: {value:g} is not within {bounds[0]:g}..{bounds[1]:g}")
    return value


# -------------------------------------------------------------------------------- agent state


@dataclass(frozen=True)
class AgentState:
    """An agent's state (``agent/<id>/state``): position and velocity in the map frame.

    Attributes:
        agent_id: the agent.
        version: the mission version the bridge runs.
        sim_time_s: the vehicle's clock (``time_boot_ms``) when the position was measured.
        wall_time_s: the bridge's wall clock (Unix seconds) when it published.
        pos_m, vel_m_s: map frame.
        status: the bridge's state: ``no-mission``, ``standby``, ``active``, ``hold``,
            ``gcs-lost`` (holding while no ground station is alive, as ``on_gcs_loss`` says),
            ``link-lost``, ``stopped``.
        rejected: inputs the bridge has refused so far (malformed or hostile Zenoh payloads
            of its process, bad MAVLink datagrams on its vehicle link).
    """

    agent_id: int
    version: int
    sim_time_s: float
    wall_time_s: float
    pos_m: tuple[float, float, float]
    vel_m_s: tuple[float, float, float]
    status: str
    rejected: int = 0

    def encode(self) -> bytes:
        # formatted by hand: this runs every tick in every bridge, and json.dumps of a dict
        # with rounded floats costs several times more for the same bytes
        p, v = self.pos_m, self.vel_m_s
        return (
            f'{{"id":{self.agent_id:d},"v":{self.version:d},"t":{self.sim_time_s:.6f},"wall":{self.wall_time_s:.6f},'
            f'"pos":[{p[0]:.4f},{p[1]:.4f},{p[2]:.4f}],"vel":[{v[0]:.4f},{v[1]:.4f},{v[2]:.4f}],'
            f'"status":{json.dumps(self.status)},"rej":{self.rejected:d}}}'
        ).encode()

    @staticmethod
    def decode(payload: bytes, expected_id: int | None = None) -> AgentState:
        doc = _json(payload)
        agent_id = doc.get("id")
        if isinstance(agent_id, bool) or not isinstance(agent_id, int) or agent_id < 1:
            raise CodecError("id: not an agent id")
        if expected_id is not None and agent_id != expected_id:
            raise CodecError(f"id: {agent_id} published on agent {expected_id}'s key")
        version = doc.get("v", 0)
        if isinstance(version, bool) or not isinstance(version, int):
            raise CodecError("v: not a version")
        status = doc.get("status")
        if not isinstance(status, str) or len(status) > 32:
            raise CodecError("status: not a short string")
        return AgentState(
            agent_id,
            version,
            _number(doc, "t", limit=1e10),
            _number(doc, "wall", limit=1e11),
            _vec3(doc.get("pos"), "pos"),
            _vec3(doc.get("vel"), "vel"),
            status,
            _count(doc, "rej"),
        )


@dataclass(frozen=True)
class Coverage:
    """A follower's (or leader's) coverage report (``agent/<id>/coverage``).

    Attributes:
        agent_id: the agent.
        sim_time_s: its vehicle clock at the decision.
        weights: in-neighbour id -> weight (empty for leaders).
        zone_count: targets seen inside the zone.
        zone_state: ``ok``, ``regenerated``, ``degenerate``, ``empty`` (or ``leader``).
        setpoint_m: the setpoint sent, map frame.
        status: the bridge's state (as in :class:`AgentState`).
        latency_ms: from the newest neighbour state used to the setpoint sent (wall clock).
        setpoints_sent: setpoints the bridge has sent its vehicle so far (a reader of these
            reports, sent only every few ticks, gets the setpoint rate from it).
    """

    agent_id: int
    sim_time_s: float
    weights: dict[int, float]
    zone_count: int
    zone_state: str
    setpoint_m: tuple[float, float, float]
    status: str
    latency_ms: float = 0.0
    setpoints_sent: int = 0

    def encode(self) -> bytes:
        return json.dumps(
            {
                "id": self.agent_id,
                "t": round(self.sim_time_s, 6),
                "weights": {str(k): round(v, 9) for k, v in self.weights.items()},
                "zone_count": self.zone_count,
                "zone_state": self.zone_state,
                "setpoint": [round(c, 4) for c in self.setpoint_m],
                "status": self.status,
                "latency_ms": round(self.latency_ms, 3),
                "sent": self.setpoints_sent,
            },
            separators=(",", ":"),
        ).encode()

    @staticmethod
    def decode(payload: bytes, expected_id: int | None = None) -> Coverage:
        """The report in ``payload``; with ``expected_id`` (the id in the key it came on), one
        that names another agent is refused: a bridge may speak only for itself."""
        doc = _json(payload)
        agent_id = doc.get("id")
        if isinstance(agent_id, bool) or not isinstance(agent_id, int) or agent_id < 1:
            raise CodecError("id: not an agent id")
        if expected_id is not None and agent_id != expected_id:
            raise CodecError(f"id: {agent_id} published on agent {expected_id}'s key")
        raw = doc.get("weights", {})
        if not isinstance(raw, dict) or len(raw) > 8:
            raise CodecError("weights: not a table")
        weights = {}
        for k, v in raw.items():
            the_id = parse_agent_id(k)
            if (
                the_id is None
                or isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
            ):
                raise CodecError("weights: id -> finite number")
            weights[the_id] = float(v)
        count = doc.get("zone_count", 0)
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise CodecError("zone_count: not a count")
        sp = _vec3(doc.get("setpoint"), "setpoint")
        zone_state = doc.get("zone_state", "")
        status = doc.get("status", "")
        if not isinstance(zone_state, str) or not isinstance(status, str):
            raise CodecError("zone_state, status: strings")
        return Coverage(
            agent_id,
            _number(doc, "t", limit=1e10),
            weights,
            count,
            zone_state[:32],
            sp,
            status[:32],
            _number(doc, "latency_ms", 0.0, limit=1e9),
            _count(doc, "sent"),
        )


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
        rows = ",".join(
            f"[{p[0]:.3f},{p[1]:.3f},{p[2]:.3f},{v[0]:.3f},{v[1]:.3f},{v[2]:.3f}]"
            for p, v in zip(self.pos_m, self.vel_m_s, strict=True)
        )
        ids = "" if self.ids is None else ',"ids":[' + ",".join(str(int(i)) for i in self.ids) + "]"
        return f'{{"id":{self.agent_id:d},"t":{self.sim_time_s:.6f},"vehicles":[{rows}]{ids}}}'.encode()

    @staticmethod
    def decode(payload: bytes, expected_id: int | None = None) -> Nearby:
        doc = _json(payload)
        agent_id = doc.get("id")
        if isinstance(agent_id, bool) or not isinstance(agent_id, int) or agent_id < 1:
            raise CodecError("id: not an agent id")
        if expected_id is not None and agent_id != expected_id:
            raise CodecError(f"id: {agent_id} on agent {expected_id}'s key")
        raw = doc.get("vehicles")
        if not isinstance(raw, list) or len(raw) > MAX_NEARBY:
            raise CodecError(f"vehicles: a list of at most {MAX_NEARBY} vehicles")
        rows = _points(raw, "vehicles", (6,)) if raw else np.zeros((0, 6))
        ids = None
        if "ids" in doc:
            raw_ids = doc["ids"]
            if (
                not isinstance(raw_ids, list)
                or len(raw_ids) != len(rows)
                or not all(
                    isinstance(i, int) and not isinstance(i, bool) and 0 <= i <= MAX_AGENT_ID for i in raw_ids
                )
            ):
                raise CodecError("ids: one agent id per vehicle")
            ids = np.array(raw_ids, dtype=np.int64)
        return Nearby(agent_id, _number(doc, "t", limit=1e10), rows[:, :3], rows[:, 3:], ids)
