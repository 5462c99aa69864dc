"""One companion computer's decisions, with no I/O: the bridge's policy.

A :class:`BridgePolicy` takes what its agent learns (the mission, its vehicle's position, its
in-neighbours' states, its sensor's answers, the proximity sensor's readings, the ground
station's liveliness) and, at every tick, gives the setpoint to send, its status, and the
zone query to ask next. Everything it knows of the fleet comes from the mission (its
in-neighbours, or its target if it leads), its in-neighbours' states, and the targets its sensor
reports inside its zone. Times are the caller's: wall seconds (``now_wall``) and the vehicle's
simulated seconds; a test drives it in simulated time with no socket.

Its adapters: :class:`agent_bridge.bridge.Bridge` (the vehicle's MAVLink link) and
:class:`agent_bridge.host.BridgeHost` (Zenoh and the ticks).
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from covernet import geometry, placement
from covernet.law import STATE_DEGENERATE, STATE_NAMES, Decision, FollowerLaw
from covernet.separation import clearance_of, limit_speed, separate_one
from fleet.codecs import AgentSpec, AgentState, Coverage, Mission, Nearby, ZoneQuery, ZoneTargets
from fleet.simpace import SimPace
from fleet.states import FLYING_STATUSES, BridgeStatus, MissionPhase, ZoneState

log = logging.getLogger(__name__)

#: Neighbour positions within this of the last decision's reuse it, metres.
REUSE_TOL_M = 1e-4
#: No LOCAL_POSITION_NED for this long (simulated seconds; wall seconds at real time) and the
#: vehicle link counts as lost.
LINK_TIMEOUT_S = 1.0
#: A proximity reading stands until the next one (the sensor sends an empty one when the last
#: vehicle leaves); one older than this (simulated seconds) is too old to carry forward and
#: counts as a lost sensor.
NEARBY_HOLD_S = 0.5
#: Simulated seconds a zone query waits for the sensor's answer (one is in flight at a time):
#: simulated, so that a slow-paced, loaded sitl still answers in time.
SENSOR_QUERY_TIMEOUT_S = 0.5
#: A zone short of one target's worth blends in its regeneration: the last regenerated answer
#: serves, carried onto the zone, while every vertex is within ``tol`` of the zone it was asked
#: for, or within the sensor's margin and younger than this (simulated seconds), so a settled
#: follower decides on its own zone's regeneration and one in transit asks at most this often.
REGEN_REFRESH_S = 0.5
#: The ground station gone this long (simulated seconds) counts as lost for the mission's
#: ``on_gcs_loss`` policy (its liveliness token goes when its process or its link dies).
GCS_LOSS_S = 1.0
#: The deceleration a hold plans its stopping point with (ArduCopter's WPNAV_ACCEL default), m/s².
HOLD_DECEL_M_S2 = 2.5
#: States a neighbour must report for its position to be used.
USABLE = FLYING_STATUSES


@dataclass
class SensorCache:
    """A zone answer: the zone it was asked for, its margin, and the targets it returned."""

    zone: np.ndarray
    margin_m: float
    points: np.ndarray
    intensity: np.ndarray
    regenerated: bool
    #: the vehicle's simulated time when the answer came
    sim_time_s: float = 0.0
    wide_frame: tuple[np.ndarray, np.ndarray] | None = None
    #: a regenerated answer's targets in barycentric coordinates of its zone ``(L, n+1)``
    lattice: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not self.regenerated and self.margin_m > 0:
            self.wide_frame = geometry.frame_of(ZoneQuery(self.zone, self.margin_m).widened())
        frame = geometry.frame_of(self.zone) if self.regenerated else None
        if frame is not None:
            origin, inverse = frame
            tail = (self.points - origin) @ inverse.T
            self.lattice = np.column_stack([1.0 - tail.sum(axis=1), tail])

    def covers(self, zone: np.ndarray, tol_m: float) -> bool:
        """Whether this answer still describes ``zone`` ``(n+1, n)``: inside the widened zone
        it was asked for, or (for a regenerated answer, whose targets are the lattice of one
        zone) every vertex within ``tol_m`` of that zone's."""
        if self.regenerated or self.margin_m <= 0:
            return bool(np.abs(zone - self.zone).max() <= tol_m)
        if self.wide_frame is None:
            return False
        origin, inverse = self.wide_frame
        tail = (zone - origin) @ inverse.T
        return bool((tail >= 0).all() and (tail.sum(axis=1) <= 1).all())

    def moved_to(self, zone: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A regenerated answer's targets carried to ``zone`` ``(n+1, n)``: each at the same
        barycentric coordinates, so all stay strictly inside the zone (their intensities are
        those the sensor smoothed for the zone it was asked for). ``(L, n)``, ``(L,)``."""
        if self.lattice is None:
            return self.points, self.intensity
        return self.lattice @ np.asarray(zone, dtype=float), self.intensity


@dataclass
class BridgeStats:
    """What the bridge did: setpoints sent of those due (ticks in coverage or hold with a live
    link; ``ticks_due`` counts those a starved process never ran), decisions, sensor queries,
    stale-neighbour holds, and the neighbour-state -> setpoint latencies (ms, wall clock, the
    newest neighbour state used)."""

    setpoints: int = 0
    due: int = 0
    first_due_wall: float | None = None
    last_due_wall: float | None = None
    #: ticks due from the first due to the last, at the tick rate of each moment
    ticks_due: float = 0.0
    decisions: int = 0
    queries: int = 0
    rejected_samples: int = 0
    stale_events: int = 0
    latency_ms: list[float] = field(default_factory=list)
    reaction_ms: list[float] = field(default_factory=list)


@functools.lru_cache(maxsize=4)
def _ranks_of(fleet: str, version: int, in_neighbours: tuple) -> dict[int, tuple[int, int]]:
    return placement.ranks_from_in_neighbours(dict(in_neighbours))


def mission_ranks(mission: Mission) -> dict[int, tuple[int, int]]:
    """Every agent's (layer, id) rank in a mission, computed once per mission version (the
    bridges of a process share it)."""
    nbrs = tuple((a, spec.in_neighbours) for a, spec in sorted(mission.agents.items()))
    return _ranks_of(mission.fleet, mission.version, nbrs)


def _reported(vec: np.ndarray) -> tuple[float, float, float]:
    """A 3-vector as the state reports it: to 0.1 mm (m/s), which keeps the messages short."""
    return (round(float(vec[0]), 4), round(float(vec[1]), 4), round(float(vec[2]), 4))


def stopping_point(pos_m: np.ndarray, vel_m_s: np.ndarray, decel_m_s2: float) -> np.ndarray:
    """Where a vehicle at ``pos_m`` ``(3,)`` moving at ``vel_m_s`` ``(3,)`` comes to rest
    braking horizontally at ``decel_m_s2`` (a target there is reached without turning back);
    altitude kept."""
    out = np.array(pos_m, dtype=float)
    out[:2] += vel_m_s[:2] * (float(np.hypot(vel_m_s[0], vel_m_s[1])) / (2.0 * decel_m_s2))
    return out


class BridgePolicy:
    """The decisions of one agent's companion computer.

    Args:
        agent_id: the agent (paper numbering).
        system_id: its vehicle's MAVLink system id if known (else the mission's, or learned
            by the link from the vehicle's heartbeat).
    """

    def __init__(self, agent_id: int, system_id: int | None = None) -> None:
        self.agent_id = agent_id
        self.vehicle_sysid = system_id
        self.mission: Mission | None = None
        self.spec: AgentSpec | None = None
        self.law: FollowerLaw | None = None
        #: every agent's (layer, id) rank in the mission, and what the placement keeps clear of
        self.rank: dict[int, tuple[int, int]] = {}
        self.clearance: placement.Clearance | None = None
        self.neighbours: dict[int, AgentState] = {}
        self.neighbour_seen_wall: dict[int, float] = {}
        #: the last widened answer, and the last regenerated one (for a zone without targets)
        self.sensor: SensorCache | None = None
        self.regen: SensorCache | None = None
        self.nearby: Nearby | None = None
        self.nearby_wall = -math.inf
        self.separation_acts = 0
        self.nearby_stale = 0
        self._nearby_was_stale = False
        #: wall time the ground station's liveliness token went (None: it is alive), set by the host
        self.gcs_lost_wall: float | None = None
        self._gcs_hold = False
        self.query_pending_since: float | None = None
        self.pos_m: np.ndarray | None = None
        self.vel_m_s = np.zeros(3)
        self.sim_time_s = 0.0
        self.position_wall = -math.inf
        #: the simulation's pace as this vehicle's clock shows it (1 on a real vehicle)
        self.pace = SimPace(1.0)
        self.setpoint: np.ndarray | None = None
        self.hold_setpoint: np.ndarray | None = None
        self.status = BridgeStatus.NO_MISSION
        self.reason = ""
        self.weights: dict[int, float] = {}
        self.zone_count = 0
        self.zone_state = ZoneState.NONE
        self.stats = BridgeStats()
        self._last_inputs: tuple | None = None
        self._latency_ms: float | None = None
        self._reaction_ms = 0.0

    # ------------------------------------------------------------------------- mission

    def set_mission(self, mission: Mission) -> None:
        """Take a mission (or a new version, or a new phase of the same one)."""
        spec = mission.agents.get(self.agent_id)
        if spec is None:
            log.warning(
                "agent %d: mission %s v%d has no agent %d; waiting",
                self.agent_id,
                mission.fleet,
                mission.version,
                self.agent_id,
            )
            return
        new_geometry = self.mission is None or mission.version != self.mission.version
        entering_hold = mission.phase == MissionPhase.HOLD and (
            self.mission is None or self.mission.phase != MissionPhase.HOLD
        )
        self.mission = mission
        self.spec = spec
        self.pace.asked = mission.time_scale
        if spec.system_id:
            self.vehicle_sysid = spec.system_id
        self._last_inputs = None
        if new_geometry:
            log.info(
                "agent %d: mission %s v%d (%s)", self.agent_id, mission.fleet, mission.version, spec.role
            )
            self.sensor = self.regen = None
            self.neighbours = {j: s for j, s in self.neighbours.items() if j in spec.in_neighbours}
            if spec.role == "follower":
                clear = None if mission.separation is None else clearance_of(mission.separation)
                self.clearance = clear
                self.law = FollowerLaw(
                    mission.dim,
                    mission.epsilon,
                    "osqp",
                    mission.centroid,
                    None if clear is None else clear.clear_m,
                )
                self.rank = mission_ranks(mission)
        if entering_hold:
            self.hold_setpoint = (
                self.setpoint.copy()
                if self.setpoint is not None
                else (None if self.pos_m is None else self.pos_m.copy())
            )

    @property
    def in_neighbours(self) -> tuple[int, ...]:
        return self.spec.in_neighbours if self.spec is not None else ()

    # ------------------------------------------------------------------------------ inputs

    def on_position(self, pos_m: np.ndarray, vel_m_s: np.ndarray, sim_time_s: float, now_wall: float) -> None:
        """The vehicle's position and velocity ``(3,)`` (map frame, metres, m/s) at its
        simulated time ``sim_time_s``, received at ``now_wall``."""
        self.pos_m, self.vel_m_s = np.asarray(pos_m, dtype=float), np.asarray(vel_m_s, dtype=float)
        self.sim_time_s = sim_time_s
        self.position_wall = now_wall
        self.pace.observe(sim_time_s, now_wall)

    def link_ok(self, now_wall: float) -> bool:
        """Whether the vehicle reported its position within ``LINK_TIMEOUT_S`` (simulated)."""
        scale = min(self.pace.rate(), 1.0)
        return self.pos_m is not None and now_wall - self.position_wall <= LINK_TIMEOUT_S / scale

    def on_neighbour(self, state: AgentState, now_wall: float) -> None:
        if state.agent_id in self.in_neighbours:
            self.neighbours[state.agent_id] = state
            self.neighbour_seen_wall[state.agent_id] = now_wall

    def on_nearby(self, reading: Nearby, now_wall: float) -> None:
        self.nearby, self.nearby_wall = reading, now_wall

    def separated(self, setpoint: np.ndarray, now_wall: float) -> np.ndarray:
        """The setpoint to send: the law's, moved away from the vehicles the proximity
        sensor reports near (``covernet.separation``); the law's when nobody is near or the
        mission keeps no separation. Every position is carried forward to this moment (the
        vehicle's own, from its last LOCAL_POSITION_NED, and the others', from the reading) so
        that the delays of the links do not eat into the separation. A reading older than
        NEARBY_HOLD_S is not used, counted in ``nearby_stale``, and the vehicle brakes where it
        is (its carried-forward position, at the setpoint's altitude) until a new one comes."""
        mission = self.mission
        reading = self.nearby
        if mission is None or mission.separation is None or self.pos_m is None:
            return setpoint
        now_sim_s = self.sim_time_s + max(now_wall - self.position_wall, 0.0) * self.pace.rate()
        if reading is None or len(reading.pos_m) == 0:
            # the sensor publishes while someone is near and once empty when the last one
            # leaves: an empty reading stays true however old it is
            return setpoint if self._holding() else limit_speed(setpoint, self.pos_m, mission.separation)
        age_s = now_sim_s - reading.sim_time_s
        own_age_s = min(now_sim_s - self.sim_time_s, NEARBY_HOLD_S)
        pos_m = self.pos_m + self.vel_m_s * own_age_s
        if age_s > NEARBY_HOLD_S:
            # the sensor has gone quiet: who is near is not known, so brake where the vehicle
            # is rather than fly the law's setpoint unchecked
            self.nearby_stale += 1
            if not self._nearby_was_stale:
                log.warning(
                    "agent %d: proximity reading %.2f s old (simulated); braking until a new one",
                    self.agent_id,
                    age_s,
                )
            self._nearby_was_stale = True
            return np.array([pos_m[0], pos_m[1], setpoint[2]])
        if self._nearby_was_stale:
            log.info("agent %d: proximity readings again; covering", self.agent_id)
            self._nearby_was_stale = False
        others = reading.pos_m + reading.vel_m_s * max(age_s, 0.0)
        out = separate_one(
            setpoint, pos_m, self.vel_m_s, others, mission.separation, self._holding(), reading.vel_m_s
        )
        if not np.array_equal(out, setpoint):
            self.separation_acts += 1
        return out

    def _holding(self) -> bool:
        """Flying to a fixed hold point: the operator's, or a lost gcs's."""
        return self.status == BridgeStatus.GCS_LOST or (
            self.status == BridgeStatus.HOLD and self.mission.phase == MissionPhase.HOLD
        )

    def on_sensor(self, query: ZoneQuery, answer: ZoneTargets) -> None:
        """Take the sensor's answer to ``query``. A regenerated answer to a widened query also
        says that the widened zone holds no target: that is kept as an empty answer for it, so
        the follower does not ask again while its zone stays inside."""
        dim = self.mission.dim if self.mission else 2
        points, intensity = answer.positions[:, :dim], answer.intensity
        self.query_pending_since = None
        if query.regenerate and not answer.regenerated:
            return  # a zone too flat to regenerate: it says nothing of the targets
        if answer.regenerated:
            self.regen = SensorCache(query.zone, 0.0, points, intensity, True, self.sim_time_s)
            if query.margin_m > 0 and not query.regenerate:
                self.sensor = SensorCache(query.zone, query.margin_m, np.zeros((0, dim)), np.zeros(0), False)
        else:
            self.sensor = SensorCache(query.zone, query.margin_m, points, intensity, False, self.sim_time_s)

    def query_timeout_wall_s(self) -> float:
        """Wall seconds a zone query may wait for its answer at the simulation's pace."""
        return SENSOR_QUERY_TIMEOUT_S / self.pace.rate()

    # -------------------------------------------------------------------------------- tick

    def own_state(self, now_wall: float, rejected: int = 0) -> AgentState | None:
        """The state to publish this tick (None before the vehicle's first position);
        ``rejected``: the payloads refused so far (by the vehicle link and the host)."""
        if self.pos_m is None:
            return None
        status = self.status
        if not self.link_ok(now_wall):
            status = BridgeStatus.LINK_LOST
        version = self.mission.version if self.mission else 0
        return AgentState(
            self.agent_id,
            version,
            self.sim_time_s,
            now_wall,
            _reported(self.pos_m),
            _reported(self.vel_m_s),
            status,
            rejected,
        )

    def neighbours_fresh(self, tick_wall: float) -> bool:
        """Whether every in-neighbour has reported since this tick began."""
        return all(self.neighbour_seen_wall.get(j, -math.inf) >= tick_wall - 1e-3 for j in self.in_neighbours)

    def step(self, now_wall: float) -> tuple[np.ndarray | None, ZoneQuery | None]:
        """This tick: the setpoint to send (the law's or a hold's, kept clear of the vehicles
        near, see :meth:`separated`; None: send nothing) and a sensor query to send (or None)."""
        setpoint, query = self.decide(now_wall)
        if setpoint is not None:  # covering or holding: never closer than the separation
            setpoint = self.separated(setpoint, now_wall)
        return setpoint, query

    def setpoint_due(self, now_wall: float) -> bool:
        """Whether a setpoint is due this tick (covering or holding, with a live link)."""
        m = self.mission
        return (
            m is not None and m.phase in (MissionPhase.COVERAGE, MissionPhase.HOLD) and self.link_ok(now_wall)
        )

    def decide(self, now_wall: float) -> tuple[np.ndarray | None, ZoneQuery | None]:
        """This tick's setpoint (None: send nothing) and a sensor query to send (or None)."""
        mission = self.mission
        if mission is None or self.spec is None:
            self.status, self.reason = BridgeStatus.NO_MISSION, "waiting for a mission"
            return None, None
        if not self.link_ok(now_wall):
            self.status, self.reason = BridgeStatus.LINK_LOST, "no position from the vehicle"
            return None, None
        phase = mission.phase
        if phase in (MissionPhase.LAND, MissionPhase.RTL):
            self.status, self.reason = BridgeStatus.STOPPED, f"fleet in {phase}"
            self.setpoint = None
            return None, None
        if phase == MissionPhase.STANDBY:
            self.status, self.reason = BridgeStatus.STANDBY, "waiting for coverage to start"
            return None, None
        if phase == MissionPhase.HOLD:
            self.status, self.reason = BridgeStatus.HOLD, "operator hold"
            if self.hold_setpoint is None:
                self.hold_setpoint = self.pos_m.copy()
            return self.hold_setpoint, None
        if self._gcs_lost(now_wall):
            # the fleet file says hold while no ground station watches: brake and stay there
            if not self._gcs_hold:
                self._gcs_hold = True
                self.hold_setpoint = stopping_point(self.pos_m, self.vel_m_s, HOLD_DECEL_M_S2)
                log.warning("agent %d: ground station lost; holding position", self.agent_id)
            # its own status: a new gcs that finds the fleet so takes it over in coverage, not
            # in an operator's hold
            self.status, self.reason = BridgeStatus.GCS_LOST, "holding until a ground station is back"
            return self.hold_setpoint, None
        if self._gcs_hold:
            self._gcs_hold, self.hold_setpoint = False, None
            log.info("agent %d: ground station back; covering again", self.agent_id)
        if self.spec.role != "follower":
            self.status, self.reason = BridgeStatus.ACTIVE, ""
            self.setpoint = np.array(self.spec.target, dtype=float)
            self.zone_state = ZoneState.LEADER
            return self.setpoint, None
        return self._follow(now_wall)

    def _gcs_lost(self, now_wall: float) -> bool:
        mission = self.mission
        return (
            mission.on_gcs_loss == "hold"
            and self.gcs_lost_wall is not None
            and (now_wall - self.gcs_lost_wall) * self.pace.rate() >= GCS_LOSS_S
        )

    def _follow(self, now_wall: float) -> tuple[np.ndarray | None, ZoneQuery | None]:
        mission = self.mission
        stale_wall = mission.stale_after_s / self.pace.rate()
        missing = [
            j
            for j in self.in_neighbours
            if j not in self.neighbours
            or now_wall - self.neighbour_seen_wall.get(j, -math.inf) > stale_wall
            or self.neighbours[j].status not in USABLE
        ]
        if missing:
            # a stale or vanished neighbour: hold the last safe setpoint, report, resume later
            if self.status != BridgeStatus.HOLD:
                self.stats.stale_events += 1
            self.status, self.reason = BridgeStatus.HOLD, f"neighbour {missing[0]} stale"
            if self.setpoint is None:
                self.setpoint = self.pos_m.copy()
            return self.setpoint, None
        nbr = np.array([self.neighbours[j].pos_m for j in self.in_neighbours])
        last = self._last_inputs
        if (
            last is not None
            and last[1] is self.sensor
            and last[2] is self.regen
            and last[3] is self._placement_input()
            and np.abs(nbr - last[0]).max() <= REUSE_TOL_M
        ):
            # the same inputs (to the vehicles' noise floor) give the same decision: reuse it
            self.status, self.reason = BridgeStatus.ACTIVE, ""
            self._stamp(now_wall)
            return self.setpoint, None
        zone = nbr[:, : mission.dim]
        decision, query = self._decide_zone(nbr, zone)
        self.stats.decisions += 1
        self.status, self.reason = BridgeStatus.ACTIVE, ""
        self.weights = {j: float(w) for j, w in zip(self.in_neighbours, decision.weights, strict=True)}
        self.zone_count = decision.zone_count
        self.setpoint = decision.setpoint
        self._last_inputs = (nbr, self.sensor, self.regen, self._placement_input()) if query is None else None
        self._stamp(now_wall)
        if (
            query is not None
            and self.query_pending_since is not None
            and now_wall - self.query_pending_since < self.query_timeout_wall_s()
        ):
            # one query in flight at a time, until answered or timed out: a slow fleet's sitl
            # answers later than a fixed half second, and asking again then doubled its load
            query = None
        if query is not None:
            self.query_pending_since = now_wall
            self.stats.queries += 1
        return self.setpoint, query

    def _decide_zone(self, nbr: np.ndarray, zone: np.ndarray) -> tuple[Decision, ZoneQuery | None]:
        """The law's decision on the targets known in ``zone`` ``(n+1, n)``, and the query to
        send for a better answer (or None).

        The widened answer's targets serve while the zone stays inside the region it covered
        (a new query goes out when it leaves, and the old targets serve meanwhile). A zone
        whose targets come to under one target's worth (none, or a few near its faces) blends
        in the last regenerated answer carried onto it (its lattice at the same barycentric
        coordinates), and asks for its own once a vertex has moved ``tol``, at most every
        ``REGEN_REFRESH_S`` while within ``sensor_margin_m``."""
        mission = self.mission
        dim = mission.dim
        real, regen = self.sensor, self.regen
        tol = max(0.02, 0.002 * float(np.ptp(zone, axis=0).max()))
        query = None
        if real is None or not real.covers(zone, tol):
            query = ZoneQuery(zone, mission.sensor_margin_m)
        points, intensity = (
            (real.points, real.intensity) if real is not None else (np.zeros((0, dim)), np.zeros(0))
        )
        earlier = self._earlier_xy(nbr)
        regenerated = regen.moved_to(zone) if regen is not None else None
        decision = self.law.decide(nbr, points, intensity, None, self.pos_m, earlier, regenerated)
        if (
            decision.state != STATE_DEGENERATE
            and decision.share < 1.0
            and query is None
            and not self._regen_serves(zone, tol)
        ):
            query = ZoneQuery(zone, 0.0, regenerate=True)
        self.zone_state = STATE_NAMES.get(decision.state, str(decision.state))
        return decision, query

    def _regen_serves(self, zone: np.ndarray, tol_m: float) -> bool:
        """Whether the last regenerated answer still serves ``zone`` (see :meth:`_decide_zone`)."""
        regen = self.regen
        if regen is None:
            return False
        if regen.covers(zone, tol_m):
            return True
        young = self.sim_time_s - regen.sim_time_s < REGEN_REFRESH_S
        return young and regen.covers(zone, max(tol_m, self.mission.sensor_margin_m))

    def _placement_input(self) -> Nearby | None:
        """The proximity reading when the placement reads it (a new one makes a new decision)."""
        reading = self.nearby
        if self.clearance is None or reading is None or not len(reading.pos_m):
            return None
        return reading

    def _earlier_xy(self, nbr: np.ndarray) -> np.ndarray | None:
        """``(M, 2)`` where the agents ranked before this follower that it knows of will be in
        ``placement.YIELD_LEAD_S`` (its in-neighbours, and those its proximity sensor reports
        within ``near_m``), for the placement (which keeps those within reach of its zone's
        centroid); None without a clearance."""
        clear = self.clearance
        if clear is None or self.pos_m is None:
            return None
        vel = np.array([self.neighbours[j].vel_m_s for j in self.in_neighbours])
        parts = [placement.ahead(nbr[:, :2], vel[:, :2])]
        reading = self.nearby
        if reading is not None and reading.ids is not None and len(reading.ids):
            me = self.rank.get(self.agent_id, (0, self.agent_id))
            earlier = np.array(
                [self.rank.get(int(j), (1 << 30, int(j))) < me for j in reading.ids], dtype=bool
            )
            near = np.hypot(*(reading.pos_m[:, :2] - self.pos_m[:2]).T) <= clear.near_m
            keep = earlier & near
            if keep.any():
                parts.append(placement.ahead(reading.pos_m[keep, :2], reading.vel_m_s[keep, :2]))
        return np.vstack(parts)

    def _stamp(self, now_wall: float) -> None:
        """Note the ages of the newest neighbour state this decision used: since it was
        published (end to end through the router) and since it arrived here (the bridge's own
        reaction time)."""
        nbrs = self.in_neighbours
        self._latency_ms = (now_wall - max(self.neighbours[j].wall_time_s for j in nbrs)) * 1e3
        self._reaction_ms = (now_wall - max(self.neighbour_seen_wall[j] for j in nbrs)) * 1e3

    def note_sent(self, sent_after_ms: float) -> None:
        """A follower's setpoint went out ``sent_after_ms`` after its decision: keep the
        latency from the newest neighbour state it used (published, and received)."""
        if self._latency_ms is None:
            return
        st = self.stats
        st.latency_ms.append(sent_after_ms + self._latency_ms)
        st.reaction_ms.append(sent_after_ms + self._reaction_ms)
        if len(st.latency_ms) > 20000:
            del st.latency_ms[:10000]
            del st.reaction_ms[:10000]

    def coverage(self, setpoint: np.ndarray) -> Coverage:
        """This tick's coverage message: weights, zone, the setpoint sent, status, latency."""
        lat = self.stats.latency_ms[-1] if self.stats.latency_ms else 0.0
        return Coverage(
            self.agent_id,
            self.sim_time_s,
            dict(self.weights),
            self.zone_count,
            self.zone_state,
            tuple(setpoint),
            self.status,
            lat,
            self.stats.setpoints,
        )
