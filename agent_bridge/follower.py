"""How a follower's bridge decides from its zone: the law on the targets its sensor reported,
which zone query to send next, and when the inputs are the same as last tick's.

:class:`FollowerDecisions` is a part of :class:`agent_bridge.policy.BridgePolicy` (its base
class), apart so that the policy module stays the bridge's state machine (mission, phases,
link, ground station, separation); it works on the policy's attributes, declared below.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from agent_bridge.sensorcache import SensorCache
from agent_bridge.stats import BridgeStats
from covernet import placement
from covernet.law import STATE_DEGENERATE, STATE_NAMES, Decision, FollowerLaw
from fleet.codecs import AgentState, Mission, Nearby, ZoneQuery, ZoneTargets
from fleet.simpace import SimPace
from fleet.states import FLYING_STATUSES, BridgeStatus

#: Neighbour positions within this of the last decision's reuse it, metres.
REUSE_TOL_M = 1e-4
#: Simulated seconds a zone query waits for the sensor's answer (one is in flight at a time):
#: simulated, so that a slow-paced, loaded sitl still answers in time.
SENSOR_QUERY_TIMEOUT_S = 0.5
#: A zone short of one target's worth blends in its regeneration: the last regenerated answer
#: serves, carried onto the zone, while every vertex is within ``tol`` of the zone it was asked
#: for, or within the sensor's margin and younger than this (simulated seconds), so a settled
#: follower decides on its own zone's regeneration and one in transit asks at most this often.
REGEN_REFRESH_S = 0.5
#: States a neighbour must report for its position to be used.
USABLE = FLYING_STATUSES


@functools.lru_cache(maxsize=4)
def _ranks_of(fleet: str, version: int, in_neighbours: tuple) -> dict[int, tuple[int, int]]:
    return placement.ranks_from_in_neighbours(dict(in_neighbours))


def mission_ranks(mission: Mission) -> dict[int, tuple[int, int]]:
    """Every agent's (layer, id) rank in a mission, computed once per mission version (the
    bridges of a process share it)."""
    nbrs = tuple((a, spec.in_neighbours) for a, spec in sorted(mission.agents.items()))
    return _ranks_of(mission.fleet, mission.version, nbrs)


class FollowerDecisions:
    """A follower's decisions on its zone (the base of :class:`agent_bridge.policy.BridgePolicy`,
    which sets every attribute declared here)."""

    agent_id: int
    mission: Mission | None
    law: FollowerLaw | None
    rank: dict[int, tuple[int, int]]
    clearance: placement.Clearance | None
    neighbours: dict[int, AgentState]
    neighbour_seen_wall: dict[int, float]
    sensor: SensorCache | None
    regen: SensorCache | None
    nearby: Nearby | None
    query_pending_since: float | None
    pos_m: np.ndarray | None
    sim_time_s: float
    pace: SimPace
    setpoint: np.ndarray | None
    status: str
    reason: str
    weights: dict[int, float]
    zone_count: int
    zone_state: str
    stats: BridgeStats
    in_neighbours: tuple[int, ...]
    _last_inputs: tuple | None
    _latency_ms: float | None
    _reaction_ms: float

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
