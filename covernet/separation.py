"""Separation between vehicles: a correction of each agent's setpoint that keeps every pair
apart in the horizontal plane while the fleet flies the coverage law.

The paper's law steers each follower to a convex combination of its in-neighbours and says
nothing about the other agents: in transit from a take-off grid two agents of different zones
came within 0.2 m of each other in the dry run. This layer needs only what an onboard
proximity sensor (ADS-B In, Remote ID, a detect-and-avoid radar) reports: the positions of the
vehicles within a few metres, and the agent's own velocity.

It is a buffered Voronoi cell (Zhou, Wang, Bandyopadhyay and Schwager, "Fast, on-line collision
avoidance for dynamic vehicles using buffered Voronoi cells", IEEE RA-L 2017), made for a
position-controlled vehicle that needs time and room to stop. Each agent may move its setpoint
towards a vehicle ``j`` at distance ``d`` by at most

    limit_j = (d - min_m - margin_m) / 2 - horizon_s * s_j - s_j**2 / (2 * brake_m_s2)

where ``s_j`` is its own speed towards ``j``: half of the gap beyond the distance to keep (``j``
takes the other half), less what it covers before a correction reaches its autopilot
(``horizon_s``: sensing age, control tick and link latency) and what it needs to brake at the
autopilot's acceleration limit (ArduCopter's WPNAV_ACCEL, 2.5 m/s² by default). The limit is
never below zero unless the pair is already too close (then each is sent back by half the
shortfall): a setpoint where a vehicle is brakes it as hard as its autopilot can, and one
further back would only fly it back afterwards. The law's setpoint is projected
onto the cell these half-planes bound, which keeps its part along the cell's faces, so two
agents slide past each other instead of stopping. Because every half-plane leaves the agent's
own position inside it while the pair is farther apart than ``min_m + margin_m``, and a shaped
position target is approached without overshoot, the pair does not come closer than that.
Far from everyone, and at any configuration whose agents are at least ``min_m + margin_m``
apart (the plan's, for one), the setpoint is the law's, so the plan's fixed point is untouched.

Sliding along the faces does not get an agent past two vehicles closer together than it can
pass between: it stops at the corner of its cell nearest its goal, and a crowd of such agents
stalls for good (on the 1,461-agent mission, dozens of followers 5-20 m from their plan). The
buffered-Voronoi paper resolves it with a right-hand rule; here an agent that the cell would keep from
making ``BLOCKED_PROGRESS`` of its way (and whose goal is farther than the distance to keep)
aims ``RIGHT_HAND_TURN_RAD`` to the right of its goal instead, projected onto the same cell.
Every agent turns the same way, so two that meet head-on pass each other like traffic, and one
behind a wall walks along it to its end. The cell bounds the turned setpoint as it bounds the
law's, so the turn costs no separation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

#: Projections onto the faces of a cell left empty by pairs already too close.
PROJECTION_ROUNDS = 20
#: An agent is blocked when its cell lets it make less than this share of its way to the goal
#: (of at most a metre of it).
BLOCKED_PROGRESS = 0.1
#: A blocked agent aims this far to the right (clockwise, seen from above) of its goal.
RIGHT_HAND_TURN_RAD = math.radians(90.0)


@dataclass(frozen=True)
class SeparationParams:
    """Attributes:
    min_m: the separation to keep, metres (horizontal).
    margin_m: kept beyond ``min_m`` at rest.
    horizon_s: what an agent covers before its correction acts, as seconds of its own speed
        towards the other (sensing age, control tick, link and autopilot latency).
    brake_m_s2: the deceleration the vehicle can count on (the autopilot's limit).
    sense_m: the proximity sensor's range (vehicles farther away are not reported).
    max_speed_m_s: a cap on the speed a setpoint asks for, m/s (0: none). The cell cannot stop
        a vehicle that first sees another ``sense_m`` away while closing faster than it can
        brake within its half of the gap; :func:`range_speed_m_s` is the speed that can
        (3.5 m/s for an 8 m range), and the cap keeps every setpoint within the braking
        distance ``max_speed_m_s**2 / (2 * brake_m_s2)`` of the vehicle.
    """

    min_m: float = 1.0
    margin_m: float = 0.2
    horizon_s: float = 0.3
    brake_m_s2: float = 2.5
    sense_m: float = 8.0
    max_speed_m_s: float = 0.0

    def __post_init__(self) -> None:
        if not (self.min_m > 0 and self.margin_m >= 0 and self.horizon_s >= 0 and self.brake_m_s2 > 0):
            raise ValueError("separation: min_m and brake_m_s2 must be > 0, margin_m and horizon_s >= 0")
        if self.sense_m <= self.min_m + self.margin_m:
            raise ValueError("separation: sense_m must exceed min_m + margin_m")
        if self.max_speed_m_s < 0:
            raise ValueError("separation: max_speed_m_s must be >= 0 (0: no cap)")


def range_speed_m_s(params: SeparationParams) -> float:
    """The speed from which a vehicle stops within its half of the sensor's range beyond the
    distance kept: ``horizon_s * v + v**2 / (2 * brake_m_s2) = (sense_m - min_m - margin_m) / 2``,
    m/s."""
    a, h = params.brake_m_s2, params.horizon_s
    room = (params.sense_m - params.min_m - params.margin_m) / 2.0
    return a * (-h + math.sqrt(h * h + 2.0 * room / a))


def limit_speed(setpoint_m: np.ndarray, pos_m: np.ndarray, params: SeparationParams) -> np.ndarray:
    """``setpoint_m`` ``(3,)`` moved towards ``pos_m`` ``(3,)`` so that it lies within the
    horizontal braking distance of ``params.max_speed_m_s`` (an autopilot that shapes its
    target at ``brake_m_s2`` then flies towards it no faster); unchanged without a cap."""
    out = np.array(setpoint_m, dtype=float)
    if params.max_speed_m_s <= 0:
        return out
    reach_m = params.max_speed_m_s**2 / (2.0 * params.brake_m_s2)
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

    Returns:
        ``(3,)`` the setpoint to send (the law's when nobody is near); altitude unchanged.
    """
    out = np.array(setpoint_m, dtype=float) if holding else limit_speed(setpoint_m, pos_m, params)
    if len(others_pos_m) == 0:
        return out
    rel = pos_m[None, :2] - np.asarray(others_pos_m, dtype=float)[:, :2]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    near = dist <= params.sense_m
    if not near.any():
        return out
    rel, dist = rel[near], dist[near]
    # unit vectors from each other vehicle to this one (any direction for one exactly here)
    away = np.where(dist[:, None] > 1e-6, rel / np.maximum(dist, 1e-6)[:, None], [1.0, 0.0])
    towards = np.maximum(-(away @ np.asarray(vel_m_s, dtype=float)[:2]), 0.0)
    half_gap = (dist - params.min_m - params.margin_m) / 2.0
    limit = half_gap - params.horizon_s * towards - towards**2 / (2.0 * params.brake_m_s2)
    # closing too fast for the gap: a setpoint where the vehicle is already brakes it as hard
    # as its autopilot can, one further back would only fly it back afterwards; only a pair
    # already too close is pushed apart, by half its shortfall each
    limit = np.maximum(limit, np.minimum(half_gap, 0.0))
    if holding:
        limit = np.where(half_gap < 0.0, half_gap, np.inf)
    wanted = out[:2] - pos_m[:2]
    step = _project(wanted, away, limit)
    way_m = float(np.hypot(*wanted))
    if not holding and way_m > params.min_m + params.margin_m:
        goal_dir = wanted / way_m
        if step @ goal_dir < BLOCKED_PROGRESS * min(way_m, 1.0):
            step = _project(_turned_right(goal_dir) * min(way_m, params.sense_m / 2), away, limit)
    out[:2] = pos_m[:2] + step
    return out


def _turned_right(direction: np.ndarray) -> np.ndarray:
    """``direction`` ``(2,)`` (x east, y north) turned ``RIGHT_HAND_TURN_RAD`` clockwise."""
    c, s = math.cos(RIGHT_HAND_TURN_RAD), math.sin(RIGHT_HAND_TURN_RAD)
    return np.array([c * direction[0] + s * direction[1], -s * direction[0] + c * direction[1]])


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
    i, j = np.triu_indices(len(limit), 1)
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


def separate_fleet(
    setpoints_m: np.ndarray, pos_m: np.ndarray, vel_m_s: np.ndarray, params: SeparationParams
) -> np.ndarray:
    """Every agent's corrected setpoint, each from the vehicles within its sensor's range
    (what :func:`separate_one` does on each vehicle, for the dry run).

    Args:
        setpoints_m, pos_m, vel_m_s: ``(N, 3)``.

    Returns:
        ``(N, 3)`` setpoints.
    """
    out = np.array(setpoints_m, dtype=float)
    if params.max_speed_m_s > 0:
        out = np.array([limit_speed(sp, p, params) for sp, p in zip(out, pos_m, strict=True)]).reshape(
            out.shape
        )
    tree = cKDTree(pos_m[:, :2])
    pairs = tree.query_pairs(params.sense_m, output_type="ndarray")
    if len(pairs) == 0:
        return out
    near: dict[int, list[int]] = {}
    for a, b in pairs:
        near.setdefault(int(a), []).append(int(b))
        near.setdefault(int(b), []).append(int(a))
    for i, js in near.items():
        out[i] = separate_one(setpoints_m[i], pos_m[i], vel_m_s[i], pos_m[js], params)
    return out
