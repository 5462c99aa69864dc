"""Separation between vehicles: a correction of each agent's setpoint that keeps every pair
apart in the horizontal plane while the fleet flies the coverage law, from what an onboard
proximity sensor (ADS-B In, Remote ID) reports and the agent's own velocity.

It is a buffered Voronoi cell (Zhou, Wang, Bandyopadhyay and Schwager, IEEE RA-L 2017) for a
position-controlled vehicle that needs time and room to stop. Towards a vehicle ``j`` at
distance ``d`` an agent may move its setpoint by at most

    limit_j = (d - min_m - margin_m) / 2 - horizon_s * s_j - s_j**2 / (2 * brake_m_s2)

(``s_j``: its own speed towards ``j``): its half of the gap beyond the distance to keep, less
what it covers before a correction acts and what it needs to brake. The law's setpoint is
projected onto the cell these half-planes bound, so two agents slide past each other; where
everyone is at least ``min_m + margin_m`` apart (the plan) the setpoint is the law's. A
blocked agent turns right (:data:`RIGHT_HAND_TURN_RAD`) so that two that meet pass like
traffic, and aims along the shortest way round the vehicles standing in its way
(:func:`detour_offset`); the cell bounds every such setpoint, so none costs separation.
History and figures: ``bench/NOTES.md``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from covernet.placement import Clearance

#: Projections onto the faces of a cell left empty by pairs already too close.
PROJECTION_ROUNDS = 20
#: An agent is blocked when its cell lets it make less than this share of its way to the goal
#: (of at most a metre of it).
BLOCKED_PROGRESS = 0.1
#: A blocked agent aims this far to the right (clockwise, seen from above) of its goal, at most
#: this far away.
RIGHT_HAND_TURN_RAD = math.radians(90.0)
TURN_REACH_M = 4.0


#: A reported vehicle slower than this stands (settled, hovering), m/s: the way to the goal is
#: planned round the standing ones (:func:`detour_offset`), the cell handles the moving ones.
STANDING_M_S = 0.3
#: The way round standing vehicles keeps this much more than the cell's distance at rest, metres:
#: a gap the way goes through is one the cell lets the vehicle through.
DETOUR_SLACK_M = 0.05
#: The way is planned round at most this many standing vehicles, the nearest, and only those
#: within ``NEAR_M`` (what is reported at rest).
DETOUR_DISCS = 12
#: Points on each standing vehicle's circle that the way may turn at.
DETOUR_SAMPLES = 12
#: The setpoint is this far along the way (pure pursuit), or the goal if nearer, metres.
DETOUR_LOOKAHEAD_M = 1.5


#: Vehicles this near are always reported, whatever their speeds (the range at rest, which the
#: placement counts on: :func:`clearance_of`).
NEAR_M = 10.0
#: A follower's placement keeps clear of the agents ranked before it within this of its zone's
#: centroid (:class:`covernet.placement.Clearance`): a push up to ``NEAR_M - PLACE_REACH_M``
#: leaves every one of them within the sensor's range at rest.
PLACE_REACH_M = 6.0
#: The share of ``margin_m`` the cell keeps at rest (the plan keeps all of it).
REST_SHARE = 0.25
#: Vehicles within this of each other's altitude share a level, metres: the proximity sensor
#: reports them, the cells keep them apart, and the closest approach is judged among them (one
#: taking off below another is not in its way).
BAND_M = 2.0
#: Reported this much farther than the stopping room needs, metres.
REPORT_SLACK_M = 1.0


@dataclass(frozen=True)
class SeparationParams:
    """Attributes:
    min_m: the separation to keep, metres (horizontal).
    margin_m: kept beyond ``min_m`` at rest (``REST_SHARE`` of it by the cell, all of it by the
        plan).
    horizon_s: what an agent covers before its correction acts, as seconds of its own speed
        towards the other: sensing age, control tick and link, and the autopilot's tracking lag
        (a shaped vehicle at low speed stands 0.39 s of its speed on, at the leaders' gains
        0.55 s).
    brake_m_s2: the deceleration the vehicle can count on (the autopilot's limit).
    sense_m: the range of the vehicle's traffic receiver (ADS-B In, Remote ID), metres. Its
        reports keep the vehicles within :func:`report_radius_m` (those that can matter at the
        two vehicles' speeds, at least ``NEAR_M``), and the speed is capped at what the range
        lets a vehicle stop from (:func:`range_speed_m_s`: 12.9 m/s for 100 m, above the
        12.4 m/s the vehicles reach: WPNAV_SPEED and the tracking law's overshoot).
    max_speed_m_s: a lower cap on the speed a setpoint asks for, m/s (0: only the range's).
    """

    min_m: float = 1.0
    margin_m: float = 0.4
    horizon_s: float = 0.6
    brake_m_s2: float = 2.5
    sense_m: float = 100.0
    max_speed_m_s: float = 0.0

    def __post_init__(self) -> None:
        if not (self.min_m > 0 and self.margin_m >= 0 and self.horizon_s >= 0 and self.brake_m_s2 > 0):
            raise ValueError("separation: min_m and brake_m_s2 must be > 0, margin_m and horizon_s >= 0")
        if self.sense_m <= self.min_m + self.margin_m + REPORT_SLACK_M:
            raise ValueError(
                f"separation: sense_m must exceed min_m + margin_m + {REPORT_SLACK_M:g} m (the room to stop in)"
            )
        if self.max_speed_m_s < 0:
            raise ValueError("separation: max_speed_m_s must be >= 0 (0: only the sensor range's cap)")

    @property
    def rest_m(self) -> float:
        """The distance the cell keeps at rest: ``min_m`` and ``REST_SHARE`` of the margin. The
        plan keeps the whole margin (:func:`clearance_of`), so an agent ranked before another
        can always come nearer to it than the later one's placement allows, and the later one
        gives way."""
        return self.min_m + REST_SHARE * self.margin_m

    @property
    def speed_cap_m_s(self) -> float:
        """The speed every setpoint is held to: the sensor range's, or ``max_speed_m_s`` if
        lower."""
        cap = range_speed_m_s(self)
        return min(cap, self.max_speed_m_s) if self.max_speed_m_s > 0 else cap


def clearance_of(params: SeparationParams) -> Clearance:
    """The clearance the plan and the flight keep between the agents' points: the whole
    distance the separation keeps, from the agents reported at rest (``NEAR_M``)."""
    near = min(NEAR_M, params.sense_m)
    return Clearance(params.min_m + params.margin_m, min(PLACE_REACH_M, near), near)


def stop_room_m(params: SeparationParams, speed_m_s: np.ndarray | float) -> np.ndarray | float:
    """What a vehicle covers from ``speed_m_s`` before it stands: ``horizon_s`` of it, then
    braking at ``brake_m_s2``, metres."""
    return params.horizon_s * speed_m_s + np.square(speed_m_s) / (2.0 * params.brake_m_s2)


def own_reach_m(params: SeparationParams, towards_m_s: np.ndarray, speed_m_s: float) -> np.ndarray:
    """How far this vehicle may come towards each other one (``towards_m_s`` ``(M,)``, m/s)
    before it stands, at its horizontal speed ``speed_m_s``. Closing at ``u`` it covers
    ``horizon_s * u`` before a correction acts, then brakes; but its autopilot slews the
    whole velocity vector at ``brake_m_s2``, so while the velocity turns towards a setpoint that
    slides along a face, the part towards the other falls slower than ``brake_m_s2``: by at
    most ``u * |dv| / (2 brake_m_s2)`` of travel for a velocity change ``|dv|``, taken as twice
    the speed (a turn to a new velocity as fast). Moving away: nothing (it is given no credit
    for the room it leaves, since it may brake harder than ``brake_m_s2``)."""
    closing = np.maximum(np.asarray(towards_m_s, dtype=float), 0.0)
    return params.horizon_s * closing + closing * np.maximum(speed_m_s, closing) / params.brake_m_s2


def report_radius_m(
    params: SeparationParams, speed_a_m_s: np.ndarray | float, speed_b_m_s: np.ndarray | float
) -> np.ndarray:
    """How near two vehicles at these speeds (m/s, horizontal) must be for their proximity
    sensors to report each other: within their distance kept, the faster one's stopping room
    twice over (each takes half the gap) and what both close in ``horizon_s`` (a reading's
    age), plus ``REPORT_SLACK_M``; never less than ``NEAR_M``, never more than ``sense_m``."""
    fast = np.maximum(speed_a_m_s, speed_b_m_s)
    need = (
        params.rest_m
        + 2.0 * stop_room_m(params, fast)
        + params.horizon_s * (np.asarray(speed_a_m_s) + speed_b_m_s)
        + REPORT_SLACK_M
    )
    return np.clip(need, min(NEAR_M, params.sense_m), params.sense_m)


def range_speed_m_s(params: SeparationParams) -> float:
    """The speed two vehicles may fly at and still be reported to each other in time to stop:
    the ``v`` at which :func:`report_radius_m` ``(v, v)`` reaches ``sense_m``, m/s."""
    a, h = params.brake_m_s2, params.horizon_s
    room = params.sense_m - params.rest_m - REPORT_SLACK_M  # v^2/a + 4 h v = room
    return a * (-2.0 * h + math.sqrt(4.0 * h * h + room / a))


def limit_speed(setpoint_m: np.ndarray, pos_m: np.ndarray, params: SeparationParams) -> np.ndarray:
    """``setpoint_m`` ``(3,)`` moved towards ``pos_m`` ``(3,)`` so that it lies within the
    horizontal braking distance of ``params.speed_cap_m_s`` (an autopilot that shapes its
    target at ``brake_m_s2`` then flies towards it no faster)."""
    out = np.array(setpoint_m, dtype=float)
    reach_m = params.speed_cap_m_s**2 / (2.0 * params.brake_m_s2)
    step = out[:2] - pos_m[:2]
    length = float(np.hypot(*step))
    if length > reach_m:
        out[:2] = pos_m[:2] + step * (reach_m / length)
    return out


def separate_one(
    setpoint_m: np.ndarray,
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    others_pos_m: np.ndarray,
    params: SeparationParams,
    holding: bool = False,
    others_vel_m_s: np.ndarray | None = None,
) -> np.ndarray:
    """One agent's corrected setpoint.

    Args:
        setpoint_m: ``(3,)`` the law's setpoint, map frame.
        pos_m, vel_m_s: ``(3,)`` the agent's position and velocity.
        others_pos_m: ``(M, 3)`` the vehicles its sensor reports (any within ``sense_m``;
            farther ones are ignored).

        holding: the setpoint is a fixed hold point the vehicle is braking to: only a pair
            already too close acts (pushed apart), since cutting a hold point made a vehicle
            in a crowd drift metres while the fleet held.
        others_vel_m_s: ``(M, 3)`` their velocities (None: each taken as closing as fast as
            this agent, never as moving away).

    Returns:
        ``(3,)`` the setpoint to send (the law's when nobody is near); altitude unchanged.
    """
    out = np.array(setpoint_m, dtype=float) if holding else limit_speed(setpoint_m, pos_m, params)
    if len(others_pos_m) == 0:
        return out
    others = np.asarray(others_pos_m, dtype=float)
    rel = pos_m[None, :2] - others[:, :2]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    # a vehicle at another level (taking off, landing) is not in the way
    near = (dist <= params.sense_m) & (np.abs(others[:, 2] - pos_m[2]) <= BAND_M)
    if not near.any():
        return out
    rel, dist = rel[near], dist[near]
    # unit vectors from each other vehicle to this one (any direction for one exactly here)
    away = np.where(dist[:, None] > 1e-6, rel / np.maximum(dist, 1e-6)[:, None], [1.0, 0.0])
    vel = np.asarray(vel_m_s, dtype=float)[:2]
    own_reach = own_reach_m(params, -(away @ vel), float(np.hypot(*vel)))
    if others_vel_m_s is None:
        their_reach = np.maximum(own_reach, 0.0)
    else:
        their_vel = np.asarray(others_vel_m_s, dtype=float)[near][:, :2]
        their_reach = stop_room_m(params, np.maximum((their_vel * away).sum(axis=1), 0.0))
    half_gap = (dist - params.rest_m) / 2.0
    # the gap beyond the distance kept is shared half and half, less what each vehicle comes
    # towards the other before it can stand: its own stopping room and the other's (one moving
    # away is given no credit for it: it may brake harder than brake_m_s2)
    limit = half_gap - (own_reach + their_reach) / 2.0
    # braking points already too close (closing too fast for the gap): a setpoint where the
    # vehicle is brakes it as hard as its autopilot can, one further back would only fly it
    # back afterwards; only a pair already too close is pushed apart, by half its shortfall
    limit = np.maximum(limit, np.minimum(half_gap, 0.0))
    if holding:
        limit = np.where(half_gap < 0.0, half_gap, np.inf)
    goal = out[:2] - pos_m[:2]
    if not holding and others_vel_m_s is not None:
        their_speed = np.hypot(their_vel[:, 0], their_vel[:, 1])
        if way_is_clear(np.broadcast_to(goal, rel.shape), away, limit, rel, their_speed, dist, params).all():
            # what the detour and the projection below give when nothing is in the way
            out[:2] = pos_m[:2] + goal
            return out
    goal_m = float(np.hypot(*goal))
    wanted = goal
    if not holding and others_vel_m_s is not None:
        standing = (np.hypot(their_vel[:, 0], their_vel[:, 1]) < STANDING_M_S) & (dist <= NEAR_M)
        if standing.any():
            wanted = detour_offset(goal, -rel[standing], params.rest_m + DETOUR_SLACK_M)
    way_m = float(np.hypot(*wanted))
    # a face farther than any step can reach cannot bind (a projection onto a cell that holds
    # the vehicle moves no point farther from it than it was)
    reach = max(way_m, TURN_REACH_M) + max(0.0, -float(limit.min()))
    binding = limit <= reach
    away, limit = away[binding], limit[binding]
    step = _project(wanted, away, limit)
    if not holding and goal_m > params.min_m + params.margin_m and way_m > 0.0:
        way_dir = wanted / way_m
        if step @ way_dir < BLOCKED_PROGRESS * min(way_m, 1.0):
            step = _project(_turned_right(way_dir) * min(goal_m, TURN_REACH_M), away, limit)
    out[:2] = pos_m[:2] + step
    return out


#: How far inside every test :func:`way_is_clear` must be to clear a pair, metres: rounding (a
#: dot product summed in another order) never flips a decision made with this room.
CLEAR_ROOM_M = 1e-7


def way_is_clear(
    goal_m: np.ndarray,
    away: np.ndarray,
    limit_m: np.ndarray,
    rel_m: np.ndarray,
    their_speed_m_s: np.ndarray,
    dist_m: np.ndarray,
    params: SeparationParams,
) -> np.ndarray:
    """Per pair (an agent and a vehicle it is reported), whether the agent's goal is clear of
    that vehicle with ``CLEAR_ROOM_M`` to spare: inside the pair's face of the cell, and the
    vehicle, if it stands within ``NEAR_M``, neither across the straight way nor at the goal.
    An agent clear of every vehicle reported flies its goal: :func:`separate_one` would give it.

    Args:
        goal_m: ``(P, 2)`` the agent's goal, an offset from it, metres.
        away, limit_m: ``(P, 2)`` and ``(P,)`` the face (unit vector from the vehicle to the
            agent, and the limit towards it).
        rel_m, dist_m: ``(P, 2)`` agent minus vehicle, and its length.
        their_speed_m_s: ``(P,)`` the vehicle's horizontal speed.

    Returns:
        ``(P,)`` bool.
    """
    g = goal_m
    # one on another, or nearly: its direction is a convention separate_one owns
    clear = dist_m > 1e-6 + CLEAR_ROOM_M
    clear &= -(away[:, 0] * g[:, 0] + away[:, 1] * g[:, 1]) <= limit_m + 1e-9 - CLEAR_ROOM_M
    standing = (their_speed_m_s < STANDING_M_S + CLEAR_ROOM_M) & (dist_m <= NEAR_M + CLEAR_ROOM_M)
    if standing.any():
        centre, g = -rel_m[standing], g[standing]
        radius = np.minimum(params.rest_m + DETOUR_SLACK_M, np.hypot(centre[:, 0], centre[:, 1]) - 1e-3)
        gg = np.maximum(g[:, 0] * g[:, 0] + g[:, 1] * g[:, 1], 1e-24)
        t = np.clip((centre[:, 0] * g[:, 0] + centre[:, 1] * g[:, 1]) / gg, 0.0, 1.0)
        to_line = np.hypot(centre[:, 0] - t * g[:, 0], centre[:, 1] - t * g[:, 1])
        on_goal = np.hypot(centre[:, 0] - g[:, 0], centre[:, 1] - g[:, 1]) < radius + CLEAR_ROOM_M
        clear[standing] &= (to_line >= radius - 1e-9 + CLEAR_ROOM_M) & ~on_goal
    return clear


def detour_offset(goal_m: np.ndarray, standing_m: np.ndarray, radius_m: float) -> np.ndarray:
    """Where to aim on the shortest way to ``goal_m`` that keeps ``radius_m`` from every
    standing vehicle.

    Sliding along the cell's faces is greedy: a vehicle whose goal lies beyond a bay of
    vehicles already in place stops in the bay's corner, and the right-hand turn walks it out
    and back in for ever. The shortest way round standing obstacles has no such corner. It is
    found on a visibility graph over ``DETOUR_SAMPLES`` points round each one's circle.

    Args:
        goal_m: ``(2,)`` the goal, as an offset from the vehicle, metres.
        standing_m: ``(K, 2)`` the standing vehicles, offsets from the vehicle; a nearer one
            than ``radius_m`` counts as just short of here, and one within ``radius_m`` of the
            goal is not in the way to it (the cell keeps the distance from it there, and it
            is not where it is going: a plan keeps more than ``radius_m`` between points).
        radius_m: the distance the way keeps from each.

    Returns:
        ``(2,)`` ``goal_m`` itself when the straight line keeps the distance, or when no way
        does (walled in: the cell and the right-hand turn are left to it); else the point
        ``DETOUR_LOOKAHEAD_M`` along the way (or its first corner, if farther).
    """
    goal = np.asarray(goal_m, dtype=float)
    centres = np.asarray(standing_m, dtype=float).reshape(-1, 2)
    origin = np.zeros(2)
    radius = np.minimum(radius_m, np.hypot(centres[:, 0], centres[:, 1]) - 1e-3)
    # one standing on the goal is not in the way to it: the cell keeps the distance from it
    there = np.hypot(*(centres - goal).T) < radius
    centres, radius = centres[~there], radius[~there]
    to_line = _segment_distance(centres, origin, goal)
    if len(centres) == 0 or (to_line >= radius - 1e-9).all():
        return goal
    nearest = np.argsort(np.hypot(centres[:, 0], centres[:, 1]))[:DETOUR_DISCS]
    centres, radius = centres[nearest], radius[nearest]
    turn = 2.0 * math.pi * np.arange(DETOUR_SAMPLES) / DETOUR_SAMPLES
    # the points at the corners of a polygon round each circle, its sides tangent to it
    ring = centres[:, None, :] + (radius / math.cos(math.pi / DETOUR_SAMPLES))[:, None, None] * np.stack(
        [np.cos(turn), np.sin(turn)], axis=1
    )
    ring = ring.reshape(-1, 2)
    clear = (np.sqrt(((ring[:, None, :] - centres[None]) ** 2).sum(axis=-1)) >= radius - 1e-9).all(axis=1)
    nodes = np.vstack([origin, goal, ring[clear]])
    n = len(nodes)
    seen = _sees(nodes, centres, radius - 1e-6)
    length = np.sqrt(((nodes[:, None, :] - nodes[None, :, :]) ** 2).sum(axis=-1))
    edge = np.where(seen, length, np.inf)
    far = np.full(n, np.inf)
    far[0] = 0.0
    prev = np.full(n, -1)
    done = np.zeros(n, dtype=bool)
    for _ in range(n):
        u = int(np.argmin(np.where(done, np.inf, far)))
        if not np.isfinite(far[u]) or u == 1:
            break
        done[u] = True
        via = far[u] + edge[u]
        better = via < far
        far[better], prev[better] = via[better], u
    if not np.isfinite(far[1]):
        return goal
    path = [1]
    while path[-1] != 0:
        path.append(int(prev[path[-1]]))
    points = nodes[path[::-1]]
    legs = np.hypot(*np.diff(points, axis=0).T)
    ahead = min(max(DETOUR_LOOKAHEAD_M, float(legs[0])), float(legs.sum()))
    ends = np.cumsum(legs)
    k = min(int(np.searchsorted(ends, ahead - 1e-12)), len(legs) - 1)
    start = ends[k] - legs[k]
    share = (ahead - start) / legs[k] if legs[k] > 0 else 1.0
    return points[k] + share * (points[k + 1] - points[k])


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The distance of each point ``(K, 2)`` from the segment ``a``-``b`` (``(2,)`` each): ``(K,)``."""
    ab = b - a
    t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-24), 0.0, 1.0)
    return np.hypot(*(points - a - t[:, None] * ab).T)


def _sees(nodes: np.ndarray, centres: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """``(n, n)``: whether the segment between each two of ``nodes`` ``(n, 2)`` keeps
    ``radius`` ``(K,)`` from every one of ``centres`` ``(K, 2)``."""
    ax, ay = nodes[:, 0:1], nodes[:, 1:2]
    abx, aby = nodes[:, 0][None, :] - ax, nodes[:, 1][None, :] - ay
    span = np.maximum(abx * abx + aby * aby, 1e-24)
    seen = np.ones(abx.shape, dtype=bool)
    for (cx, cy), r in zip(centres, radius, strict=True):
        rx, ry = cx - ax, cy - ay
        t = np.clip((rx * abx + ry * aby) / span, 0.0, 1.0)
        dx, dy = rx - t * abx, ry - t * aby
        seen &= dx * dx + dy * dy >= r * r
    return seen


def _turned_right(direction: np.ndarray) -> np.ndarray:
    """``direction`` ``(2,)`` (x east, y north) turned ``RIGHT_HAND_TURN_RAD`` clockwise."""
    c, s = math.cos(RIGHT_HAND_TURN_RAD), math.sin(RIGHT_HAND_TURN_RAD)
    return np.array([c * direction[0] + s * direction[1], -s * direction[0] + c * direction[1]])


@functools.lru_cache(maxsize=256)
def _pairs_of(count: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(count, 1)``, made once per count (the faces of a cell: a few dozen)."""
    i, j = np.triu_indices(count, 1)
    i.flags.writeable = j.flags.writeable = False
    return i, j


def _project(offset: np.ndarray, away: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """``offset`` ``(2,)`` projected onto the cell ``{o : -o . away_j <= limit_j}``, exactly.

    The nearest point of a convex polygon to a point outside it is the foot of the
    perpendicular on one of its faces or one of its vertices, so it is the nearest feasible
    point among those (a face per vehicle near: a few dozen candidates). Cyclic projection onto
    the faces, used before, stopped after its rounds in a crowd with one setpoint in ten still
    outside the cell (by up to 12.6 m on random crowds). An empty cell (pairs already too close,
    pushed in contrary directions) falls back to that cyclic projection, bounded.
    """
    normal = -away
    finite = np.isfinite(limit)
    normal, limit = normal[finite], limit[finite]
    if len(limit) == 0 or (normal @ offset <= limit + 1e-9).all():
        return offset
    feet = offset - (normal @ offset - limit)[:, None] * normal
    i, j = _pairs_of(len(limit))
    det = normal[i, 0] * normal[j, 1] - normal[i, 1] * normal[j, 0]
    crossing = np.abs(det) > 1e-12
    i, j, det = i[crossing], j[crossing], det[crossing]
    corners = np.column_stack(
        [
            (limit[i] * normal[j, 1] - limit[j] * normal[i, 1]) / det,
            (normal[i, 0] * limit[j] - normal[j, 0] * limit[i]) / det,
        ]
    )
    candidates = np.vstack([feet, corners])
    inside = (candidates @ normal.T <= limit + 1e-9).all(axis=1)
    if inside.any():
        candidates = candidates[inside]
        return candidates[np.argmin(((candidates - offset) ** 2).sum(axis=1))]
    for _ in range(PROJECTION_ROUNDS):
        excess = normal @ offset - limit
        k = int(np.argmax(excess))
        if excess[k] <= 1e-9:
            break
        offset = offset - excess[k] * normal[k]
    return offset


def reported_pairs(
    pos_m: np.ndarray, vel_m_s: np.ndarray, params: SeparationParams, candidates: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The pairs ``(a, b)`` (each ``(P,)``, indices into ``pos_m``) whose proximity sensors
    report each other: horizontally within :func:`report_radius_m` of their speeds.

    Args:
        pos_m, vel_m_s: ``(N, 3)`` map frame.
        candidates: ``(P, 2)`` the pairs to look at (default: every pair within ``sense_m``).
    """
    speed = np.hypot(vel_m_s[:, 0], vel_m_s[:, 1])
    if candidates is None:
        radius = float(report_radius_m(params, speed.max(initial=0.0), speed.max(initial=0.0)))
        from scipy.spatial import cKDTree  # the sitl's and the dry run's only

        candidates = cKDTree(pos_m[:, :2]).query_pairs(radius, output_type="ndarray")
    empty = np.zeros(0, dtype=np.int64)
    if len(candidates) == 0:
        return empty, empty
    a, b = candidates[:, 0], candidates[:, 1]
    d = np.hypot(*(pos_m[a, :2] - pos_m[b, :2]).T)
    keep = (d <= report_radius_m(params, speed[a], speed[b])) & (np.abs(pos_m[a, 2] - pos_m[b, 2]) <= BAND_M)
    return a[keep], b[keep]
