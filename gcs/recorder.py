"""The flight log: one MCAP file per flight that survives a crash and opens in Foxglove.

:class:`FlightRecorder` writes the mission, the plan and the world's targets (ground truth,
marked as not known to the agents), every agent's state and coverage messages as the fleet sent
them (``fleet/codecs.py``), the vehicles' MAVLink messages (decoded), the gcs's events, and a
3-D scene of the fleet (``foxglove.SceneUpdate``, ``foxglove.FrameTransforms``,
``foxglove.LocationFix``). Log time is the simulation clock in integer nanoseconds, given by the
caller.

Crash safety: the writer's chunks are small (64 KiB before compression) and a daemon thread
closes the open chunk and flushes and fsyncs the file every ``flush_interval_s``, so a writer
killed with SIGKILL loses at most about that much of the flight; :mod:`gcs.logread` reads such a
file and ``gcs log repair`` rewrites it as a complete, indexed one.

Channels (topic: schema):

* ``/mission``: ``covernet.Mission``; ``/agents/state``: ``covernet.AgentState``;
  ``/agents/coverage``: ``covernet.Coverage`` (the Zenoh payloads as they travel; every agent on
  one channel, the id in the payload: a channel per agent would cost an index record per agent
  in every chunk);
* ``/ground_truth/plan``: ``covernet.Plan``; ``/ground_truth/targets``: ``covernet.Targets``;
* ``/mavlink/rx/<MSG>``, ``/mavlink/tx/<MSG>``: ``mavlink.<MSG>``;
* ``/events``: ``covernet.Event``, mirrored on ``/log``: ``foxglove.Log``;
* ``/scene/fleet`` (vehicles, setpoints, live zones), ``/scene/mission`` (leading polytope),
  ``/scene/ground_truth`` (desired positions and zones, targets): ``foxglove.SceneUpdate``;
  ``/tf``: ``foxglove.FrameTransforms`` (``map`` -> ``agent_<id>``; the 3-D panel labels the
  vehicles with these frame names); ``/location/<id>``: ``foxglove.LocationFix`` (a channel per
  vehicle, so the map panel draws one track each).

The fleet (name, network, mission parameters, home) is the MCAP metadata record
``covernet.fleet`` and the fleet file's text an attachment, so a log can be reviewed without
its fleet file.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from covernet.law import STATE_NAMES
from covernet.network import ROLE_FOLLOWER
from covernet.planning import Plan
from covernet.simulate import Flight
from covernet.targets import Targets
from fleet import frames
from fleet.codecs import AgentState, Coverage, Mission
from fleet.fleetfile import Fleet
from fleet.logmessages import Event, PlanAgent, PlanMessage, TargetRow, TargetsMessage
from fleet.states import BridgeStatus, MissionPhase, ZoneState
from gcs import foxglove as fx
from gcs import report
from gcs.mission import mission_for

log = logging.getLogger(__name__)

LOG_FORMAT = "covernet.log/1"
FLEET_METADATA = "covernet.fleet"
SOURCES = ("live", "simulate")
DIRECTIONS = ("rx", "tx")
COVERAGE_START = "coverage-start"

#: Scene and frame transforms: at most one per this much log time (10 Hz).
SCENE_INTERVAL_NS = 100_000_000
#: LocationFix of every vehicle: at most one per this much log time (2 Hz).
LOCATION_INTERVAL_NS = 500_000_000
#: The static scenes (mission polytope, plan, targets) are written again this often, so a
#: viewer that seeks into the middle of a log finds them.
STATIC_REPEAT_NS = 10_000_000_000
#: Targets drawn in the scene at most (the ground-truth channel keeps them all).
MAX_SCENE_TARGETS = 2000

_GROUND_TRUTH_META = {"ground_truth": "true", "known_to_agents": "false"}
_WARNING_KINDS = ("failsafe", "stale", "link-lost", "error", "abort", "timeout")


class FlightRecorder:
    """Writes one flight's MCAP log. Thread-safe; usable as a context manager.

    Args:
        path: the ``.mcap`` file to write (its folder is created; an existing file is replaced).
        fleet: the fleet file the flight flies.
        source: ``"live"`` (``gcs run/up``) or ``"simulate"`` (a dry run).
        chunk_size: bytes of messages per chunk before compression; a crash loses at most the
            open chunk.
        flush_interval_s: wall seconds between forced chunk ends + fsyncs (0: only when a chunk
            fills, and at :meth:`close`).
    """

    def __init__(
        self,
        path: str | Path,
        fleet: Fleet,
        *,
        source: str,
        chunk_size: int = 64 * 1024,
        flush_interval_s: float = 1.0,
    ) -> None:
        if source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES} (got {source!r})")
        if chunk_size < 1024:
            raise ValueError(f"chunk_size must be at least 1024 bytes (got {chunk_size})")
        self.path = Path(path)
        self.fleet = fleet
        self.source = source
        net = fleet.network
        self._n = net.n_agents
        self._roles = [net.role(a) for a in range(1, self._n + 1)]
        self._role_of = np.array(self._roles, dtype=object)
        self._zone_edges = _simplex_edges(net.in_neighbours - 1)
        self._home = fleet.world.home
        self._lock = threading.RLock()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._messages = 0
        self._dropped = 0
        self._timer_flushes = 0
        self._dirty = False
        self._closed = False
        self._error_logged = False
        self._coverage_started = False
        self._last_scene_ns: int | None = None
        self._last_location_ns: int | None = None
        self._last_static_ns: int | None = None
        self._static: dict[str, bytes] = {}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # closed by close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="covernet-fleet gcs.recorder")
        self._write_fleet_info()
        self._flush_all()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if flush_interval_s > 0:
            self._thread = threading.Thread(
                target=self._flush_loop, args=(float(flush_interval_s),), name="mcap-flush", daemon=True
            )
            self._thread.start()

    # ---------------------------------------------------------------------------- records

    def mission(self, t_ns: int, mission: Mission) -> None:
        """A mission version or phase as published; the first in phase ``coverage`` also writes
        the ``coverage-start`` event (unless the caller already wrote one)."""
        with self._lock:
            self._write("/mission", "covernet.Mission", t_ns, mission.encode())
            self._static["/scene/mission"] = self._mission_scene(t_ns, mission)
            self._write("/scene/mission", fx.SCENE_UPDATE, t_ns, self._static["/scene/mission"])
            if mission.phase == MissionPhase.COVERAGE and not self._coverage_started:
                self.event(t_ns, COVERAGE_START, f"mission version {mission.version} in phase coverage")

    def plan(self, t_ns: int, plan: Plan, targets: Targets) -> None:
        """The plan the flight is judged against (Algorithm 1's desired positions and weights)
        and the world's targets it was made from: ground truth, not known to the agents."""
        with self._lock:
            self._write(
                "/ground_truth/plan",
                "covernet.Plan",
                t_ns,
                plan_document(plan).encode(),
                {**_GROUND_TRUTH_META, "csv_rows": "agents"},
            )
            self._write(
                "/ground_truth/targets",
                "covernet.Targets",
                t_ns,
                targets_document(targets).encode(),
                {**_GROUND_TRUTH_META, "csv_rows": "targets"},
            )
            self._static["/scene/ground_truth"] = self._ground_truth_scene(t_ns, plan, targets)
            self._write(
                "/scene/ground_truth",
                fx.SCENE_UPDATE,
                t_ns,
                self._static["/scene/ground_truth"],
                _GROUND_TRUTH_META,
            )

    def agent_state(self, t_ns: int, state: AgentState) -> None:
        """An agent's state message as published on ``agent/<id>/state``, on ``/agents/state``."""
        self._write("/agents/state", "covernet.AgentState", t_ns, state.encode())

    def coverage(self, t_ns: int, cov: Coverage) -> None:
        """An agent's coverage message (weights, zone, setpoint) as published on
        ``agent/<id>/coverage``, on ``/agents/coverage``."""
        self._write("/agents/coverage", "covernet.Coverage", t_ns, cov.encode())

    def mavlink(self, t_ns: int, agent_id: int, msg: Any, direction: str = "rx") -> None:
        """A pymavlink message received from (``"rx"``) or sent to (``"tx"``) a vehicle, decoded
        (``msg.to_dict()``) on ``/mavlink/<rx|tx>/<TYPE>``. Record a sent message after packing it,
        so its header (system, component, sequence) is the one on the wire."""
        if direction not in DIRECTIONS:
            raise ValueError(f"direction must be 'rx' or 'tx' (got {direction!r})")
        try:
            kind = msg.get_type()
            data = fx.mavlink_payload(agent_id, msg)
        except Exception as exc:  # a message pymavlink itself cannot render
            self._drop(f"MAVLink message not recorded: {exc}")
            return
        with self._lock:
            topic = f"/mavlink/{direction}/{kind}"
            name = f"mavlink.{kind}"
            if topic not in self._channels and name not in self._schemas:
                self._register_schema(name, fx.mavlink_schema(msg))
            self._write(topic, name, t_ns, data)

    def event(self, t_ns: int, kind: str, text: str) -> None:
        """A gcs event: stage change, failsafe, stale agent, operator command, ``coverage-start``."""
        kind = str(kind)
        with self._lock:
            if kind == COVERAGE_START:
                if self._coverage_started:
                    kind = "coverage-restart"
                self._coverage_started = True
            self._write("/events", "covernet.Event", t_ns, Event(kind, str(text)).encode())
            level = fx.LOG_WARNING if any(w in kind for w in _WARNING_KINDS) else fx.LOG_INFO
            self._write("/log", fx.LOG, t_ns, fx.dumps(fx.log_message(t_ns, level, f"{kind}: {text}", "gcs")))

    def fleet_snapshot(self, t_ns: int, positions_m: np.ndarray, setpoints_m: np.ndarray | None) -> None:
        """The fleet for the 3-D view and the map, at most 10 Hz (2 Hz for the map) of log time.

        Args:
            positions_m: ``(N, 3)`` every vehicle's position, map frame, metres (NaN rows:
                unknown, left out).
            setpoints_m: ``(N, 3)`` the setpoints they track, or None.
        """
        t_ns = int(t_ns)
        if not _due(self._last_scene_ns, t_ns, SCENE_INTERVAL_NS):
            return
        pos = np.asarray(positions_m, dtype=float).reshape(-1, 3)
        sp = None if setpoints_m is None else np.asarray(setpoints_m, dtype=float).reshape(-1, 3)
        with self._lock:
            if not _due(self._last_scene_ns, t_ns, SCENE_INTERVAL_NS):
                return
            self._last_scene_ns = t_ns
            ok = np.isfinite(pos).all(axis=1)
            self._write("/scene/fleet", fx.SCENE_UPDATE, t_ns, self._fleet_scene(t_ns, pos, ok, sp))
            rows = np.flatnonzero(ok)
            tf = fx.frame_transforms_json(t_ns, [f"agent_{i + 1}" for i in rows], pos[rows])
            self._write("/tf", fx.FRAME_TRANSFORMS, t_ns, tf, _ROWS_TF)
            if _due(self._last_location_ns, t_ns, LOCATION_INTERVAL_NS):
                self._last_location_ns = t_ns
                self._locations(t_ns, pos, ok)
            if self._static and _due(self._last_static_ns, t_ns, STATIC_REPEAT_NS):
                if self._last_static_ns is not None:
                    for topic, data in self._static.items():
                        meta = _GROUND_TRUTH_META if topic == "/scene/ground_truth" else None
                        self._write(topic, fx.SCENE_UPDATE, t_ns, data, meta)
                self._last_static_ns = t_ns

    # ------------------------------------------------------------------------- lifecycle

    def flush(self) -> None:
        """End the open chunk and flush and fsync the file now."""
        with self._lock:
            if self._closed:
                return
            self._flush_all()
            fd = self._file.fileno()
            try:
                os.fsync(fd)
            except OSError as exc:
                self._drop(f"flight log fsync failed: {exc}", count=False)

    def close(self) -> None:
        """Finish the file (summary and index) and close it; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        with self._lock:
            try:
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
            finally:
                self._file.close()

    def stats(self) -> dict[str, Any]:
        """``messages`` written, ``bytes`` in the file so far, ``dropped`` (not recorded: after
        :meth:`close` or on a write error), ``channels``, ``timer_flushes``, ``closed``."""
        with self._lock:
            size = self._file.tell() if not self._file.closed else self.path.stat().st_size
            return {
                "messages": self._messages,
                "bytes": int(size),
                "dropped": self._dropped,
                "channels": len(self._channels),
                "timer_flushes": self._timer_flushes,
                "closed": self._closed,
            }

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------------- inside

    def _flush_loop(self, interval_s: float) -> None:
        while not self._stop.wait(interval_s):
            try:
                with self._lock:
                    if self._closed or not self._dirty:
                        continue
                    self._flush_all()
                    self._timer_flushes += 1
                    fd = self._file.fileno()
                os.fsync(fd)
            except (OSError, ValueError) as exc:
                self._drop(f"flight log flush failed: {exc}", count=False)

    def _flush_all(self) -> None:
        self._writer.flush()  # ends the chunk in progress and flushes the file
        self._dirty = False

    def _register_schema(self, name: str, data: bytes) -> int:
        sid = self._writer.register_schema(name=name, encoding=fx.SCHEMA_ENCODING, data=data)
        self._schemas[name] = sid
        return sid

    def _channel(self, topic: str, schema: str, metadata: dict[str, str] | None) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(schema)
            if sid is None:
                sid = self._register_schema(schema, fx.schema_bytes(schema))
            cid = self._writer.register_channel(
                topic=topic, message_encoding=fx.MESSAGE_ENCODING, schema_id=sid, metadata=metadata or {}
            )
            self._channels[topic] = cid
        return cid

    def _write(
        self, topic: str, schema: str, t_ns: int, data: bytes, metadata: dict[str, str] | None = None
    ) -> None:
        t = max(0, int(t_ns))
        with self._lock:
            if self._closed:
                self._dropped += 1
                return
            try:
                cid = self._channel(topic, schema, metadata)
                self._writer.add_message(channel_id=cid, log_time=t, data=data, publish_time=t)
            except Exception as exc:  # a full disk must not bring down the flight
                self._drop(f"flight log write failed on {topic}: {exc}")
                return
            self._messages += 1
            self._dirty = True

    def _drop(self, why: str, count: bool = True) -> None:
        if count:
            self._dropped += 1
        if not self._error_logged:
            self._error_logged = True
            log.error("%s: %s (further errors are counted, not logged)", self.path, why)

    def _write_fleet_info(self) -> None:
        fleet = self.fleet
        mission = report.mission_section(fleet)
        m = fleet.mission
        mission["faces"] = None if m.faces is None else m.faces.tolist()
        mission["regeneration_sigma_m"] = m.regeneration_sigma_m
        mission["regeneration_resolution"] = m.regeneration_resolution
        home = fleet.world.home
        self._writer.add_metadata(
            FLEET_METADATA,
            {
                "format": LOG_FORMAT,
                "source": self.source,
                "fleet": fleet.name,
                "fleet_file": fleet.path.name,
                "fleet_path": str(fleet.path),
                "created_unix_s": f"{time.time():.3f}",
                "mission": json.dumps(mission, separators=(",", ":")),
                "network": json.dumps(network_table(fleet), separators=(",", ":")),
                "home": json.dumps(
                    {
                        "latitude_deg": home.latitude_deg,
                        "longitude_deg": home.longitude_deg,
                        "altitude_m": home.altitude_m,
                    }
                ),
                "world": json.dumps(
                    {"targets": fleet.world.targets, "count": fleet.world.count, "seed": fleet.world.seed}
                ),
            },
        )
        try:
            text = fleet.path.read_bytes()
        except OSError:
            return
        self._writer.add_attachment(
            create_time=time.time_ns(),
            log_time=0,
            name=fleet.path.name,
            media_type="application/toml",
            data=text,
        )

    def _mission_scene(self, t_ns: int, mission: Mission) -> bytes:
        leaders = sorted(
            (a for a in mission.agents.values() if a.role == "boundary" and a.target is not None),
            key=lambda a: a.agent_id,
        )
        targets = [a.target for a in leaders]
        core = [a.target for a in mission.agents.values() if a.role == "core" and a.target is not None]
        if mission.dim == 2 or len(self.fleet.network.faces) == 0:
            outline = fx.lines(fx.LINE_LOOP, targets, fx.BOUNDARY_COLOR) if targets else None
        else:
            idx = _simplex_edges(self.fleet.network.faces - 1)
            outline = fx.lines(fx.LINE_LIST, targets, fx.BOUNDARY_COLOR, indices=idx.ravel())
        cubes = [fx.cube(p, 1.6, (*fx.ROLE_COLORS["boundary"][:3], 0.35)) for p in targets]
        cubes += [fx.cube(p, 1.6, (*fx.ROLE_COLORS["core"][:3], 0.35)) for p in core]
        ent = fx.entity(
            t_ns,
            "leading_polytope",
            cubes=cubes,
            line_list=[outline] if outline else [],
            metadata={"mission_version": str(mission.version), "phase": mission.phase},
        )
        return fx.dumps(fx.scene_update([ent]))

    def _ground_truth_scene(self, t_ns: int, plan: Plan, targets: Targets) -> bytes:
        desired = plan.desired_positions
        zones = fx.lines(
            fx.LINE_LIST,
            desired,
            fx.DESIRED_ZONE_COLOR,
            1.0,
            _simplex_edges(plan.network.in_neighbours - 1).ravel(),
        )
        plan_ent = fx.entity(
            t_ns,
            "plan",
            spheres=[fx.sphere(p, 0.8, fx.DESIRED_COLOR) for p in desired],
            line_list=[zones],
            metadata={"known_to_agents": "false", "what": "Algorithm 1 desired positions and zones"},
        )
        n = len(targets)
        pick = (
            np.arange(n) if n <= MAX_SCENE_TARGETS else np.linspace(0, n - 1, MAX_SCENE_TARGETS).astype(int)
        )
        spheres = [
            fx.sphere(targets.positions[k], 0.5, (0.1, 0.3 + 0.6 * float(targets.intensity[k]), 0.1, 0.9))
            for k in pick
        ]
        target_ent = fx.entity(
            t_ns,
            "targets",
            spheres=spheres,
            metadata={"known_to_agents": "false", "shown": f"{len(pick)} of {n}", "source": targets.name},
        )
        return fx.dumps(fx.scene_update([plan_ent, target_ent]))

    def _fleet_scene(self, t_ns: int, pos: np.ndarray, ok: np.ndarray, sp: np.ndarray | None) -> bytes:
        """Vehicles (leaders as cubes, followers as spheres, by role colour), the segment from each
        vehicle to its setpoint, and the live zones (edges of every follower's in-neighbour
        simplex)."""
        rows = np.flatnonzero(ok)
        if len(pos) == self._n:
            roles = self._role_of[rows]
        else:  # a snapshot that does not match the fleet: draw every vehicle as a follower
            roles = np.full(len(rows), ROLE_FOLLOWER, dtype=object)
        cubes = [
            fx.primitives_json(pos[rows[roles == r]], 1.2, fx.ROLE_COLORS[r])[1:-1]
            for r in ("boundary", "core")
            if (roles == r).any()
        ]
        entities = [
            fx.entity_json(
                t_ns,
                "vehicles",
                spheres=fx.primitives_json(
                    pos[rows[roles == ROLE_FOLLOWER]], 1.0, fx.ROLE_COLORS[ROLE_FOLLOWER]
                ),
                cubes="[" + ",".join(cubes) + "]",
            )
        ]
        if sp is not None and len(sp) == len(pos):
            good = rows[np.isfinite(sp[rows]).all(axis=1)]
            pairs = np.empty((2 * len(good), 3))
            pairs[0::2], pairs[1::2] = pos[good], sp[good]
            line = fx.line_list_json(pairs, range(len(pairs)), fx.SETPOINT_COLOR, 2.0)
            entities.append(fx.entity_json(t_ns, "setpoints", lines=line))
        edges = self._zone_edges
        if len(edges) and len(pos) == self._n:
            keep = ok[edges].all(axis=1)
            remap = np.full(len(pos), -1)
            remap[rows] = np.arange(len(rows))
            line = fx.line_list_json(pos[rows], remap[edges[keep]].ravel(), fx.ZONE_COLOR)
            entities.append(fx.entity_json(t_ns, "zones", lines=line))
        return fx.scene_update_json(entities)

    def _locations(self, t_ns: int, pos: np.ndarray, ok: np.ndarray) -> None:
        h = self._home
        lat, lon, alt = frames.map_to_global(pos, h.latitude_deg, h.longitude_deg, h.altitude_m)
        for i in np.flatnonzero(ok):
            role = self._roles[i] if i < self._n else ROLE_FOLLOWER
            doc = fx.location_fix(t_ns, f"agent_{i + 1}", lat[i], lon[i], alt[i], fx.ROLE_COLORS[role])
            self._write(f"/location/{i + 1}", fx.LOCATION_FIX, t_ns, fx.dumps(doc))


_ROWS_TF = {"csv_rows": "transforms"}


def _due(last_ns: int | None, t_ns: int, interval_ns: int) -> bool:
    """Throttle on log time; a clock that jumps back (a restarted simulation) starts over."""
    return last_ns is None or t_ns - last_ns >= interval_ns or t_ns < last_ns


def _simplex_edges(simplices: np.ndarray) -> np.ndarray:
    """``(E, 2)`` vertex pairs of the edges of ``(S, k)`` simplices (0-based rows)."""
    simplices = np.asarray(simplices, dtype=np.int64)
    if simplices.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = list(combinations(range(simplices.shape[1]), 2))
    return np.concatenate([simplices[:, [a, b]] for a, b in pairs])


# ------------------------------------------------------------------------------- documents


def network_table(fleet: Fleet) -> list[dict[str, Any]]:
    """Every agent's id, role, layer, in-neighbours (simplex order) and MAVLink system id."""
    net = fleet.network
    return [
        {
            "id": a,
            "role": net.role(a),
            "layer": int(net.layer[a]),
            "in_neighbours": list(net.neighbours_of(a)),
            "system_id": fleet.vehicle(a).system_id,
        }
        for a in range(1, net.n_agents + 1)
    ]


def plan_document(plan: Plan) -> PlanMessage:
    """The ``covernet.Plan`` message: desired positions and weights of every agent."""
    net = plan.network
    agents = []
    for a in range(1, net.n_agents + 1):
        role = net.role(a)
        weights: list[float] = []
        count = state = None
        if role == ROLE_FOLLOWER:
            row = a - net.first_follower
            weights = [float(w) for w in plan.desired_weights[row]]
            count, state = int(plan.zone_counts[row]), str(plan.zone_state[row])
        position = plan.position(a)
        agents.append(
            PlanAgent(
                a,
                role,
                int(net.layer[a]),
                [int(j) for j in net.neighbours_of(a)],
                (float(position[0]), float(position[1]), float(position[2])),
                weights,
                count,
                state,
            )
        )
    min_weight = float(plan.min_desired_weight) if len(plan.desired_weights) else 0.0
    return PlanMessage(False, plan.normalization, min_weight, agents)


def targets_document(targets: Targets) -> TargetsMessage:
    """The ``covernet.Targets`` message: every target of the world."""
    rows = [
        TargetRow(p[0], p[1], p[2], i)
        for p, i in zip(targets.positions.tolist(), targets.intensity.tolist(), strict=True)
    ]
    return TargetsMessage(False, targets.name, len(rows), rows)


# ---------------------------------------------------------------------- the dry run as a log


def dry_run_mission(fleet: Fleet, phase: str = "coverage") -> Mission:
    """The mission message a gcs would publish for this fleet (version 1, time scale 1; a dry
    run's followers see their whole zone, with no sensor margin)."""
    return mission_for(fleet, 1, phase, sensor_margin_m=0.0)


def record_dry_run(
    path: str | Path,
    fleet: Fleet,
    plan: Plan,
    targets: Targets,
    flight: Flight,
    started_unix_s: float | None = None,
) -> dict[str, Any]:
    """Write a dry run (:func:`covernet.simulate.simulate`) as a flight log, through the same
    recorder as a live flight: the mission in phase coverage and ``coverage-start`` at t = 0, the
    plan and targets, every tick's agent states and coverage messages, fleet snapshots, and an
    end event. Velocities are the backward differences of the positions (0 at the start); the
    wall clock of a tick is its share of the run's wall time from ``started_unix_s``.

    Returns:
        The recorder's :meth:`FlightRecorder.stats` after closing.
    """
    net = fleet.network
    n = net.n_agents
    t_s = flight.t_s
    ticks = len(t_s)
    rate_hz = 1.0 / float(t_s[1] - t_s[0]) if ticks > 1 else fleet.mission.setpoint_rate_hz
    started = time.time() - flight.wall_s if started_unix_s is None else started_unix_s
    first = net.first_follower
    nbrs = [net.neighbours_of(a) for a in range(first, n + 1)]
    vel = np.zeros_like(flight.positions)
    vel[1:] = np.diff(flight.positions, axis=0) * rate_hz
    with FlightRecorder(path, fleet, source="simulate", flush_interval_s=0) as rec:
        rec.mission(0, dry_run_mission(fleet))
        rec.plan(0, plan, targets)
        for k in range(ticks):
            t_ns = round(float(t_s[k]) * 1e9)
            wall = started + flight.wall_s * (k / max(1, ticks - 1))
            pos, v, sp = flight.positions[k].tolist(), vel[k].tolist(), flight.setpoints[k].tolist()
            for i in range(n):
                rec.agent_state(
                    t_ns, AgentState(i + 1, 1, t_s[k], wall, tuple(pos[i]), tuple(v[i]), BridgeStatus.ACTIVE)
                )
            for i in range(first - 1):
                rec.coverage(
                    t_ns,
                    Coverage(
                        i + 1, float(t_s[k]), {}, 0, ZoneState.LEADER, tuple(sp[i]), BridgeStatus.ACTIVE
                    ),
                )
            w = flight.weights[k].tolist()
            counts = flight.zone_counts[k].tolist()
            states = flight.zone_state[k].tolist()
            for row, ids in enumerate(nbrs):
                rec.coverage(
                    t_ns,
                    Coverage(
                        first + row,
                        float(t_s[k]),
                        dict(zip(ids, w[row], strict=True)),
                        int(counts[row]),
                        STATE_NAMES.get(int(states[row]), "ok"),
                        tuple(sp[first - 1 + row]),
                        BridgeStatus.ACTIVE,
                    ),
                )
            rec.fleet_snapshot(t_ns, flight.positions[k], flight.setpoints[k])
        end_ns = round(float(t_s[-1]) * 1e9) if ticks else 0
        rec.event(
            end_ns,
            "flight-end",
            f"dry run: {float(t_s[-1]) if ticks else 0.0:.2f} s of flight in {flight.wall_s:.3f} s",
        )
    return rec.stats()
