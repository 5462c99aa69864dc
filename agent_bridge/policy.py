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

import logging
import math

import numpy as np

from agent_bridge.follower import REGEN_REFRESH_S as REGEN_REFRESH_S
from agent_bridge.follower import REUSE_TOL_M as REUSE_TOL_M
from agent_bridge.follower import SENSOR_QUERY_TIMEOUT_S as SENSOR_QUERY_TIMEOUT_S
from agent_bridge.follower import USABLE as USABLE
from agent_bridge.follower import FollowerDecisions
from agent_bridge.follower import mission_ranks as mission_ranks
from agent_bridge.sensorcache import SensorCache as SensorCache
from agent_bridge.stats import BridgeStats
from covernet import placement
from covernet.law import FollowerLaw
from covernet.separation import clearance_of, limit_speed, separate_one
from fleet.codecs import AgentSpec, AgentState, Coverage, Mission, Nearby, ZoneQuery
from fleet.simpace import SimPace
from fleet.states import BridgeStatus, MissionPhase, ZoneState

log = logging.getLogger(__name__)

#: No LOCAL_POSITION_NED for this long (simulated seconds; wall seconds at real time) and the
#: vehicle link counts as lost.
LINK_TIMEOUT_S = 1.0
#: A proximity reading stands until the next one (the sensor sends an empty one when the last
#: vehicle leaves); one older than this (simulated seconds) is too old to carry forward and
#: counts as a lost sensor.
NEARBY_HOLD_S = 0.5
#: The ground station gone this long (simulated seconds) counts as lost for the mission's
#: ``on_gcs_loss`` policy (its liveliness token goes when its process or its link dies).
GCS_LOSS_S = 1.0
#: The deceleration a hold plans its stopping point with (ArduCopter's WPNAV_ACCEL default), m/s².
HOLD_DECEL_M_S2 = 2.5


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


class BridgePolicy(FollowerDecisions):
    """The decisions of one agent's companion computer.

    Args:
        agent_id: the agent (paper numbering).
        system_id: its vehicle's MAVLink system id if known (else the mission's, or learned
            by the link from the vehicle's heartbeat).
    """

    def __init__(self, agent_id: int, system_id: int | None = None, weight_solver: str = "closed") -> None:
        self.agent_id = agent_id
        #: the weight QP's solver (:class:`covernet.law.FollowerLaw`): the closed form, or OSQP
        #: checked by it (which loads scipy)
        self.weight_solver = weight_solver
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
                    self.weight_solver,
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
