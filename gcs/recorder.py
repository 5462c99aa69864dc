"""The flight log: one MCAP file per flight that survives a crash and opens in Foxglove.

:class:`FlightRecorder` writes the mission, the plan and the world's targets (ground truth,
marked as not known to the agents), every agent's state and coverage messages as the fleet sent
them (``fleet/codecs.py``), the vehicles' MAVLink messages (decoded), the gcs's events, and a
3-D scene of the fleet (``foxglove.SceneUpdate``, ``foxglove.FrameTransforms``,
``foxglove.LocationFix``). Log time is the simulation clock in integer nanoseconds, given by the
caller.

Crash safety (:mod:`gcs.mcapwriter`): the writer's chunks are small (64 KiB before compression)
and a daemon thread closes the open chunk and flushes and fsyncs the file every
``flush_interval_s``, so a writer killed with SIGKILL loses at most about that much of the
flight; :mod:`gcs.logread` reads such a file and ``gcs log repair`` rewrites it as a complete,
indexed one. The scenes are built by :mod:`gcs.flightscene`, the fleet metadata and the
ground-truth messages by :mod:`gcs.logdocuments`.

Channels (topic: schema):

* ``/mission``: ``covernet.Mission``; ``/agents/state``: ``covernet.AgentState``;
  ``/agents/coverage``: ``covernet.Coverage`` (the Zenoh payloads as they travel; every agent on
  one channel, the id in the payload: a channel per agent would cost an index record per agent
  in every chunk);
* ``/ground_truth/plan``: ``covernet.Plan``; ``/ground_truth/targets``: ``covernet.Targets``;
* ``/mavlink/rx/<MSG>``, ``/mavlink/tx/<MSG>``: ``mavlink.<MSG>``;
* ``/events``: ``covernet.Event``, mirrored on ``/log``: ``foxglove.Log``;
* ``/fleet/tracking``: ``covernet.Tracking`` (every agent's error to the plan and a follower's
  weights beside the plan's, 10 Hz of log time: what the layout's plots read);
* ``/scene/fleet`` (vehicles, setpoints, live zones), ``/scene/mission`` (leading polytope),
  ``/scene/ground_truth`` (desired positions and zones, targets): ``foxglove.SceneUpdate``;
  ``/tf``: ``foxglove.FrameTransforms`` (``map`` -> ``agent_<id>``; the 3-D panel labels the
  vehicles with these frame names); ``/location/<id>``: ``foxglove.LocationFix`` (a channel per
  vehicle, so the map panel draws one track each).

The fleet (name, network, mission parameters, home) is the MCAP metadata record
``covernet.fleet`` and the fleet file's text an attachment, so a log can be reviewed without
its fleet file.

The live view (:class:`gcs.liveview.LiveView`) is the recorder's second sink: every message
written to the file goes to it too, encoded once, on the same topic with the same schema and
log time. A recorder may have either sink or both; without a file, a message nobody watches is
not even encoded.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from covernet.network import ROLE_FOLLOWER
from covernet.planning import Plan
from covernet.targets import Targets
from fleet import frames
from fleet.codecs import AgentState, Coverage, Mission
from fleet.fleetfile import Fleet
from fleet.logmessages import Event, TrackedAgent, Tracking
from fleet.states import MissionPhase
from gcs import foxglove as fx

# the `X as X` imports are re-exports: callers import these names from gcs.recorder
from gcs.flightscene import MAX_SCENE_TARGETS as MAX_SCENE_TARGETS
from gcs.flightscene import fleet_scene, ground_truth_scene, mission_scene, simplex_edges
from gcs.logdocuments import FLEET_METADATA as FLEET_METADATA
from gcs.logdocuments import LOG_FORMAT as LOG_FORMAT
from gcs.logdocuments import fleet_metadata
from gcs.logdocuments import network_table as network_table
from gcs.logdocuments import plan_message as plan_message
from gcs.logdocuments import targets_document as targets_document
from gcs.mcapwriter import ChunkedWriter
from gcs.mission import mission_for

if TYPE_CHECKING:
    from gcs.liveview import LiveView

log = logging.getLogger(__name__)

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

_GROUND_TRUTH_META = {"ground_truth": "true", "known_to_agents": "false"}
_PLAN_META = {**_GROUND_TRUTH_META, "csv_rows": "agents"}
_TARGETS_META = {**_GROUND_TRUTH_META, "csv_rows": "targets"}
_WARNING_KINDS = ("failsafe", "stale", "link-lost", "error", "abort", "timeout")


class FlightRecorder:
    """Writes one flight's MCAP log. Thread-safe; usable as a context manager.

    Args:
        path: the ``.mcap`` file to write (its folder is created; an existing file is replaced),
            or None: no file (a live view only).
        fleet: the fleet file the flight flies.
        source: ``"live"`` (``gcs run/up``) or ``"simulate"`` (a dry run).
        live: a live view that gets every message too (the caller starts and stops it).
        chunk_size: bytes of messages per chunk before compression; a crash loses at most the
            open chunk.
        flush_interval_s: wall seconds between forced chunk ends + fsyncs (0: only when a chunk
            fills, and at :meth:`close`).
    """

    def __init__(
        self,
        path: str | Path | None,
        fleet: Fleet,
        *,
        source: str,
        chunk_size: int = 64 * 1024,
        flush_interval_s: float = 1.0,
        live: LiveView | None = None,
    ) -> None:
        if source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES} (got {source!r})")
        if chunk_size < 1024:
            raise ValueError(f"chunk_size must be at least 1024 bytes (got {chunk_size})")
        if path is None and live is None:
            raise ValueError("a recorder needs a file, a live view or both")
        self.path = None if path is None else Path(path)
        self.live = live
        #: schema bytes registered for a name (the MAVLink ones), for the live view's channels
        self._custom_schemas: dict[str, bytes] = {}
        self.fleet = fleet
        self.source = source
        net = fleet.network
        self._n = net.n_agents
        self._roles = [net.role(a) for a in range(1, self._n + 1)]
        self._role_of = np.array(self._roles, dtype=object)
        self._zone_edges = simplex_edges(net.in_neighbours - 1)
        self._home = fleet.world.home
        self._coverage_started = False
        self._last_scene_ns: int | None = None
        self._last_location_ns: int | None = None
        self._last_static_ns: int | None = None
        self._static: dict[str, bytes] = {}
        #: the plan's positions and weights (for /fleet/tracking), and the last reported weights
        self._desired_m: np.ndarray | None = None
        self._desired_w: list[list[float]] = [[] for _ in range(self._n)]
        self._weights: list[list[float]] = [[] for _ in range(self._n)]
        self._in_nbrs = [
            net.neighbours_of(a) if net.role(a) == ROLE_FOLLOWER else [] for a in range(1, self._n + 1)
        ]
        self._out: ChunkedWriter | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._out = ChunkedWriter(
                self.path,
                chunk_size=chunk_size,
                library="covernet-fleet gcs.recorder",
                schema_data=fx.schema_bytes,
                schema_encoding=fx.SCHEMA_ENCODING,
                message_encoding=fx.MESSAGE_ENCODING,
                logger=log,
            )
        #: the writer's lock: a record's messages (a mission and its scene) stay together
        self._lock = self._out.lock if self._out is not None else threading.RLock()
        if self._out is not None:
            self._write_fleet_info()
            self._out.start_timer(flush_interval_s)
        if live is not None:
            self._advertise_live(live)

    # ---------------------------------------------------------------------------- records

    def mission(self, t_ns: int, mission: Mission) -> None:
        """A mission version or phase as published; the first in phase ``coverage`` also writes
        the ``coverage-start`` event (unless the caller already wrote one)."""
        with self._lock:
            self._write("/mission", "covernet.Mission", t_ns, mission.encode())
            self._static["/scene/mission"] = mission_scene(t_ns, mission, self.fleet.network.faces)
            self._write("/scene/mission", fx.SCENE_UPDATE, t_ns, self._static["/scene/mission"])
            if mission.phase == MissionPhase.COVERAGE and not self._coverage_started:
                self.event(t_ns, COVERAGE_START, f"mission version {mission.version} in phase coverage")

    def plan(self, t_ns: int, plan: Plan, targets: Targets) -> None:
        """The plan the flight is judged against (Algorithm 1's desired positions and weights)
        and the world's targets it was made from: ground truth, not known to the agents."""
        with self._lock:
            self._desired_m = np.asarray(plan.desired_positions, dtype=float)
            first = plan.network.first_follower
            for row, w in enumerate(np.asarray(plan.desired_weights, dtype=float).tolist()):
                if first - 1 + row < self._n:
                    self._desired_w[first - 1 + row] = w
            self._write(
                "/ground_truth/plan",
                "covernet.Plan",
                t_ns,
                plan_message(plan).encode(),
                _PLAN_META,
            )
            self._write(
                "/ground_truth/targets",
                "covernet.Targets",
                t_ns,
                targets_document(targets).encode(),
                _TARGETS_META,
            )
            self._static["/scene/ground_truth"] = ground_truth_scene(t_ns, plan, targets)
            self._write(
                "/scene/ground_truth",
                fx.SCENE_UPDATE,
                t_ns,
                self._static["/scene/ground_truth"],
                _GROUND_TRUTH_META,
            )

    def agent_state(self, t_ns: int, state: AgentState) -> None:
        """An agent's state message as published on ``agent/<id>/state``, on ``/agents/state``."""
        if self._out is None and not self.live.wants("/agents/state"):
            return
        self._write("/agents/state", "covernet.AgentState", t_ns, state.encode())

    def coverage(self, t_ns: int, cov: Coverage) -> None:
        """An agent's coverage message (weights, zone, setpoint) as published on
        ``agent/<id>/coverage``, on ``/agents/coverage``."""
        a = cov.agent_id
        if 1 <= a <= self._n and cov.weights:
            self._weights[a - 1] = [float(cov.weights.get(j, 0.0)) for j in self._in_nbrs[a - 1]]
        if self._out is None and not self.live.wants("/agents/coverage"):
            return
        self._write("/agents/coverage", "covernet.Coverage", t_ns, cov.encode())

    def mavlink(self, t_ns: int, agent_id: int, msg: Any, direction: str = "rx") -> None:
        """A pymavlink message received from (``"rx"``) or sent to (``"tx"``) a vehicle, decoded
        (``msg.to_dict()``) on ``/mavlink/<rx|tx>/<TYPE>``. Record a sent message after packing it,
        so its header (system, component, sequence) is the one on the wire."""
        if direction not in DIRECTIONS:
            raise ValueError(f"direction must be 'rx' or 'tx' (got {direction!r})")
        try:
            kind = msg.get_type()
            topic = f"/mavlink/{direction}/{kind}"
            if self._out is None and not self.live.wants(topic):
                return
            data = fx.mavlink_payload(agent_id, msg)
        except Exception as exc:  # a message pymavlink itself cannot render
            if self._out is not None:
                self._out.drop(f"MAVLink message not recorded: {exc}")
            return
        with self._lock:
            name = f"mavlink.{kind}"
            if name not in self._custom_schemas:
                self._custom_schemas[name] = fx.mavlink_schema(msg)
                if (
                    self._out is not None
                    and not self._out.has_channel(topic)
                    and not self._out.has_schema(name)
                ):
                    self._out.register_schema(name, self._custom_schemas[name])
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
            if self.live is not None:
                self.live.broadcast_time(t_ns)
            ok = np.isfinite(pos).all(axis=1)
            if self._wants("/scene/fleet"):
                scene = fleet_scene(t_ns, pos, ok, sp, self._role_of, self._zone_edges)
                self._write("/scene/fleet", fx.SCENE_UPDATE, t_ns, scene)
            if self._desired_m is not None and self._wants(TRACKING_TOPIC):
                self._write(TRACKING_TOPIC, "covernet.Tracking", t_ns, self._tracking(t_ns, pos, ok))
            if self._wants("/tf"):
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
        """End the open chunk and flush and fsync the file now (no file: nothing)."""
        if self._out is not None:
            self._out.flush()

    def close(self) -> None:
        """Finish the file (summary and index) and close it; idempotent. The live view is
        the caller's to stop."""
        if self._out is not None:
            self._out.close()

    def stats(self) -> dict[str, Any]:
        """The file's ``messages`` written, ``bytes`` in the file so far, ``dropped`` (not
        recorded: after :meth:`close` or on a write error), ``channels``, ``timer_flushes``,
        ``closed`` (all 0 / False without a file)."""
        if self._out is None:
            return {
                "messages": 0,
                "bytes": 0,
                "dropped": 0,
                "channels": 0,
                "timer_flushes": 0,
                "closed": False,
            }
        return self._out.stats()

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------------- inside

    def _wants(self, topic: str) -> bool:
        return self._out is not None or (self.live is not None and self.live.wants(topic))

    def _write(
        self, topic: str, schema: str, t_ns: int, data: bytes, metadata: dict[str, str] | None = None
    ) -> None:
        if self._out is not None:
            self._out.write(topic, schema, t_ns, data, metadata)
        live = self.live
        if live is not None:
            try:
                if not live.has_channel(topic):
                    live.advertise(
                        topic, schema, self._custom_schemas.get(schema) or fx.schema_bytes(schema), metadata
                    )
                live.write(topic, t_ns, data)
            except Exception:  # the viewer's side never stops the flight or its log
                log.debug("live view: %s not sent", topic, exc_info=True)

    def _tracking(self, t_ns: int, pos: np.ndarray, ok: np.ndarray) -> bytes:
        desired = self._desired_m
        assert desired is not None
        n = min(self._n, len(pos), len(desired))
        err = np.linalg.norm(pos[:n] - desired[:n], axis=1)
        known = ok[:n]
        rows = [
            TrackedAgent(
                i + 1,
                round(float(err[i]), 4) if known[i] else None,
                self._weights[i],
                self._desired_w[i],
            )
            for i in range(n)
        ]
        worst = round(float(err[known].max()), 4) if known.any() else None
        return Tracking(t_ns / 1e9, worst, rows).encode()

    def _advertise_live(self, live: LiveView) -> None:
        """Advertise the flight's channels before its first message, so a viewer that connects
        early subscribes to them all (the MAVLink ones come as their types are first seen)."""
        fixed = [
            ("/mission", "covernet.Mission", None),
            ("/ground_truth/plan", "covernet.Plan", _PLAN_META),
            ("/ground_truth/targets", "covernet.Targets", _TARGETS_META),
            ("/agents/state", "covernet.AgentState", None),
            ("/agents/coverage", "covernet.Coverage", None),
            ("/events", "covernet.Event", None),
            ("/log", fx.LOG, None),
            ("/scene/fleet", fx.SCENE_UPDATE, None),
            ("/scene/mission", fx.SCENE_UPDATE, None),
            ("/scene/ground_truth", fx.SCENE_UPDATE, _GROUND_TRUTH_META),
            ("/tf", fx.FRAME_TRANSFORMS, _ROWS_TF),
            (TRACKING_TOPIC, "covernet.Tracking", None),
        ]
        fixed += [(f"/location/{a}", fx.LOCATION_FIX, None) for a in range(1, self._n + 1)]
        for topic, schema, meta in fixed:
            live.advertise(topic, schema, fx.schema_bytes(schema), meta)

    def _write_fleet_info(self) -> None:
        self._out.add_metadata(FLEET_METADATA, fleet_metadata(self.fleet, self.source))
        try:
            text = self.fleet.path.read_bytes()
        except OSError:
            return
        self._out.add_attachment(
            create_time=time.time_ns(),
            log_time=0,
            name=self.fleet.path.name,
            media_type="application/toml",
            data=text,
        )

    def _locations(self, t_ns: int, pos: np.ndarray, ok: np.ndarray) -> None:
        h = self._home
        lat, lon, alt = frames.map_to_global(pos, h.latitude_deg, h.longitude_deg, h.altitude_m)
        for i in np.flatnonzero(ok):
            if not self._wants(f"/location/{i + 1}"):
                continue
            role = self._roles[i] if i < self._n else ROLE_FOLLOWER
            doc = fx.location_fix(t_ns, f"agent_{i + 1}", lat[i], lon[i], alt[i], fx.ROLE_COLORS[role])
            self._write(f"/location/{i + 1}", fx.LOCATION_FIX, t_ns, fx.dumps(doc))


_ROWS_TF = {"csv_rows": "transforms"}
#: Every agent's error to the plan and the followers' weights (:class:`fleet.logmessages.Tracking`).
TRACKING_TOPIC = "/fleet/tracking"


def _due(last_ns: int | None, t_ns: int, interval_ns: int) -> bool:
    """Throttle on log time; a clock that jumps back (a restarted simulation) starts over."""
    return last_ns is None or t_ns - last_ns >= interval_ns or t_ns < last_ns


# ------------------------------------- the dry run as a log (its ticks: gcs.dryrunlog)


def dry_run_mission(fleet: Fleet, phase: str = "coverage") -> Mission:
    """The mission message a gcs would publish for this fleet (version 1, time scale 1; a dry
    run's followers see their whole zone, with no sensor margin)."""
    return mission_for(fleet, 1, phase, sensor_margin_m=0.0)
