"""Where a follower places itself: its zone's centroid, kept clear of the agents ranked before it.

Algorithm 1 knows nothing of separation, and on ordinary maps it plans pairs of agents closer
than the distance the fleet keeps (tight clusters put half the fleet within a metre). A plan the
separation cannot reach never settles. So every follower's point, in the plan and in flight, is

    x_i = argmin |x - c_i|  over  x in Z_i^eps,  |x - r_j| >= clear_m  for every j ranked before i

with ``c_i`` the centroid of its zone's targets, ``Z_i^eps`` the points of its zone whose
barycentric coordinates are all at least ``eps`` (the weight QP's feasible set, so the weights
of ``x_i`` are all >= eps), and the agents ranked before it by (layer, id): leaders first, then
layer by layer. Where ``c_i`` is already clear, ``x_i = c_i`` and nothing changes. The agents
ranked before a follower are all its in-neighbours and what its proximity sensor reports of the
rest, so the rule is decentralized; the planner runs the same rule on every agent in rank order,
so the flight's fixed point is the plan (agents converge rank by rank, each to the point the
plan gives it once those before it are in place).

The nearest point of such a set (a convex polygon less a union of discs) to ``c`` is ``c`` itself,
the foot of ``c`` on an edge, its radial projection on a circle, or a point where two of those
boundaries meet (a polygon vertex, two circles, a circle and an edge): a few dozen candidates,
of which the nearest feasible one is the answer. Where no point of the zone is clear (a zone
smaller than the distance kept), the point farthest from those agents stands in, and the
placement says so (``BLOCKED``).

Only the horizontal plane (n = 2); a polyhedral mission's followers are not placed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covernet.network import Network

PLACED_CLEAR = 0
PLACED_PUSHED = 1
PLACED_BLOCKED = 2
PLACEMENT_NAMES = {
    PLACED_CLEAR: "clear",
    PLACED_PUSHED: "pushed",
    PLACED_BLOCKED: "blocked",
}

#: A follower keeps clear of where each agent ranked before it will be this much later (its
#: position carried by its velocity), so that it gives way before one that is coming; at rest
#: (the plan) that is where the agent is.
YIELD_LEAD_S = 0.5
#: A pushed point is placed this much beyond the distance kept, so that rounding never leaves
#: a pair a hair under it.
PUSH_SLACK_M = 1e-6
#: Feasibility tolerance of a candidate point, metres.
TOL_M = 1e-9


@dataclass(frozen=True)
class Clearance:
    """How far apart the plan and the flight keep the agents' points (the separation's distance
    at rest).

    Attributes:
        clear_m: every follower's point keeps this far (horizontally) from every agent ranked
            before it (``min_m + margin_m`` of the separation).
        reach_m: the agents ranked before a follower that it keeps clear of are those within
            this of its zone's centroid (``PLACE_REACH_M``); in flight, of those, the ones its
            in-neighbours and its proximity sensor (at least ``near_m`` around it) tell it of.
        near_m: how far around a vehicle at rest its proximity sensor always reports.
    """

    clear_m: float
    reach_m: float = 6.0
    near_m: float = 10.0

    def confirmed(self, moved_m: float) -> bool:
        """Whether a follower placed ``moved_m`` from its centroid still has every agent within
        ``reach_m`` of the centroid in its sensor's range there (so the flight places it where
        the plan does), and every other one at least ``clear_m`` away."""
        return moved_m <= min(self.near_m - self.reach_m, self.reach_m - self.clear_m)


@dataclass(frozen=True)
class Placement:
    """Attributes:
    point: ``(2,)`` where the follower places itself, map frame (x, y), metres.
    state: ``PLACED_CLEAR``, ``PLACED_PUSHED`` or ``PLACED_BLOCKED``.
    nearest: index (into ``others``) of the agent nearest the point, -1 if none.
    nearest_m: its distance, metres (inf if none).
    """

    point: np.ndarray
    state: int
    nearest: int = -1
    nearest_m: float = float("inf")


def ranks(network: Network) -> np.ndarray:
    """``(N + 1,)`` each agent id's rank (index 0 unused): leaders first, then followers by
    (layer, id). An agent keeps clear of every agent with a smaller rank."""
    ids = np.arange(network.n_agents + 1)
    order = np.lexsort((ids[1:], network.layer[1:]))  # layer, then id
    out = np.zeros(network.n_agents + 1, dtype=np.int64)
    out[1 + order] = np.arange(1, network.n_agents + 1)
    return out


def ranks_from_in_neighbours(in_neighbours: dict[int, tuple[int, ...]]) -> dict[int, tuple[int, int]]:
    """Each agent's rank key ``(layer, id)`` from the mission's in-neighbour lists (leaders have
    none and are layer 0; a follower is one layer below its deepest in-neighbour): what a
    bridge knows of the fleet. Comparing keys orders agents as :func:`ranks` does."""
    layer: dict[int, int] = {}

    def depth(agent: int, trail: tuple[int, ...] = ()) -> int:
        if agent in layer:
            return layer[agent]
        nbrs = in_neighbours.get(agent, ())
        if not nbrs or agent in trail:
            layer[agent] = 0
            return 0
        value = 1 + max(depth(j, (*trail, agent)) for j in nbrs)
        layer[agent] = value
        return value

    for agent in in_neighbours:
        depth(agent)
    return {agent: (layer[agent], agent) for agent in in_neighbours}


def ahead(pos_xy: np.ndarray, vel_xy: np.ndarray) -> np.ndarray:
    """``(M, 2)`` where agents at ``pos_xy`` moving at ``vel_xy`` (``(M, 2)`` each) will be in
    ``YIELD_LEAD_S``: the points a later follower keeps clear of."""
    return np.asarray(pos_xy, dtype=float) + YIELD_LEAD_S * np.asarray(vel_xy, dtype=float)


def shrunk_simplex(zone: np.ndarray, epsilon: float) -> np.ndarray:
    """``(n+1, n)`` vertices of the points of ``zone`` ``(n+1, n)`` whose barycentric
    coordinates are all at least ``epsilon``."""
    zone = np.asarray(zone, dtype=float)
    k = len(zone)
    return epsilon * zone.sum(axis=0) + (1.0 - k * epsilon) * zone


def place(
    goal_xy: np.ndarray,
    zone_xy: np.ndarray,
    epsilon: float,
    others_xy: np.ndarray,
    clear_m: float,
) -> Placement:
    """The nearest point to ``goal_xy`` of the ``epsilon``-shrunk zone at least ``clear_m``
    from every one of ``others_xy`` (see the module's docstring).

    Args:
        goal_xy: ``(2,)`` the zone's centroid (it may lie outside the zone: the count form).
        zone_xy: ``(3, 2)`` the zone, a non-degenerate triangle.
        epsilon: the weights' lower bound.
        others_xy: ``(M, 2)`` the agents ranked before the follower that may be near.
        clear_m: the distance to keep from each of them.

    Returns:
        The :class:`Placement`.
    """
    goal = np.asarray(goal_xy, dtype=float)[:2]
    others = np.asarray(others_xy, dtype=float).reshape(-1, 2)
    poly = shrunk_simplex(np.asarray(zone_xy, dtype=float)[:, :2], epsilon)
    normals, offsets = _halfplanes(poly)
    radius = clear_m + PUSH_SLACK_M

    def feasible(points: np.ndarray) -> np.ndarray:
        ok = (points @ normals.T <= offsets + TOL_M).all(axis=1)
        if len(others):
            d2 = ((points[:, None, :] - others[None]) ** 2).sum(-1)
            ok &= (d2 >= (clear_m - TOL_M) ** 2).all(axis=1)
        return ok

    inside = bool((normals @ goal <= offsets + TOL_M).all())
    nearest_in_zone = goal if inside else _nearest_on_edges(goal, poly)
    if feasible(nearest_in_zone[None])[0]:
        # the weight QP's own answer (the goal itself, or its projection onto the zone) is clear
        return _placement(nearest_in_zone, PLACED_CLEAR, others)
    candidates = _candidates(goal, poly, others, radius)
    good = candidates[feasible(candidates)]
    if not len(good):
        return _blocked(goal, poly, normals, offsets, candidates, others)
    return _placement(good[np.argmin(((good - goal) ** 2).sum(axis=1))], PLACED_PUSHED, others)


def _blocked(
    goal: np.ndarray,
    poly: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    candidates: np.ndarray,
    others: np.ndarray,
) -> Placement:
    """No clear point: the point of the zone farthest from ``others`` (nearest the goal on ties).

    The distance to the nearest of ``others`` peaks over a triangle at a vertex of their
    Voronoi diagram inside it, where one of its edges crosses the triangle's boundary, or at a
    vertex of the triangle: all of those are tried, so the answer is exact."""
    inside = (candidates @ normals.T <= offsets + TOL_M).all(axis=1)
    pool = np.vstack([poly, _maximin_points(poly, others), candidates[inside]])
    pool = pool[(pool @ normals.T <= offsets + TOL_M).all(axis=1)]
    d = np.sqrt(((pool[:, None, :] - others[None]) ** 2).sum(-1)).min(axis=1)
    top = pool[d >= d.max() - 1e-9]
    pick = top[np.argmin(((top - goal) ** 2).sum(axis=1))]
    return _placement(pick, PLACED_BLOCKED, others)


def _maximin_points(poly: np.ndarray, others: np.ndarray) -> np.ndarray:
    """``(P, 2)`` the points equidistant from three of ``others`` (circumcentres) and those of
    the triangle's edge lines equidistant from two of them (they may lie outside it)."""
    m = len(others)
    out = [np.zeros((0, 2))]
    if m >= 2:
        i, j = np.triu_indices(m, 1)
        mid = (others[i] + others[j]) / 2.0
        axis = others[j] - others[i]  # the bisector: (x - mid) . axis = 0
        edge = np.roll(poly, -1, axis=0) - poly
        for k in range(3):  # poly[k] + t edge[k] on the bisector
            den = axis @ edge[k]
            ok = np.abs(den) > 1e-12
            t = ((mid[ok] - poly[k]) * axis[ok]).sum(axis=1) / den[ok]
            out.append(poly[k] + t[:, None] * edge[k])
    if m >= 3:
        i, j, k = np.array([(i, j, k) for i in range(m) for j in range(i + 1, m) for k in range(j + 1, m)]).T
        p, qp, rp = others[i], others[j] - others[i], others[k] - others[i]
        d = 2.0 * (qp[:, 0] * rp[:, 1] - qp[:, 1] * rp[:, 0])
        ok = np.abs(d) > 1e-12
        p, qp, rp, d = p[ok], qp[ok], rp[ok], d[ok]
        q2, r2 = (qp**2).sum(axis=1), (rp**2).sum(axis=1)
        centre = np.column_stack([rp[:, 1] * q2 - qp[:, 1] * r2, qp[:, 0] * r2 - rp[:, 0] * q2]) / d[:, None]
        out.append(p + centre)
    return np.vstack(out)


def _nearest_on_edges(goal: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """The nearest point to ``goal`` (outside the triangle) of the triangle's edges."""
    a = poly
    ab = np.roll(poly, -1, axis=0) - a
    t = np.clip(((goal - a) * ab).sum(axis=1) / (ab**2).sum(axis=1), 0.0, 1.0)
    feet = a + t[:, None] * ab
    return feet[np.argmin(((feet - goal) ** 2).sum(axis=1))]


def _placement(point: np.ndarray, state: int, others: np.ndarray) -> Placement:
    if not len(others):
        return Placement(np.array(point, dtype=float), state)
    d = np.hypot(*(others - point).T)
    k = int(np.argmin(d))
    return Placement(np.array(point, dtype=float), state, k, float(d[k]))


def _halfplanes(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals ``(3, 2)`` and offsets ``(3,)`` of a triangle: inside iff
    ``normals @ x <= offsets``."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    edge = b - a
    normal = np.column_stack([edge[:, 1], -edge[:, 0]])
    normal /= np.hypot(normal[:, 0], normal[:, 1])[:, None]
    centre = poly.mean(axis=0)
    flip = ((centre - a) * normal).sum(axis=1) > 0
    normal[flip] *= -1.0
    return normal, (normal * a).sum(axis=1)


def _candidates(goal: np.ndarray, poly: np.ndarray, others: np.ndarray, radius: float) -> np.ndarray:
    """Every point where the nearest point to ``goal`` of the polygon less the discs can lie."""
    out = [poly]
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a
    length2 = (ab**2).sum(axis=1)
    t = np.clip(((goal - a) * ab).sum(axis=1) / length2, 0.0, 1.0)
    out.append(a + t[:, None] * ab)
    if len(others):
        rel = goal - others
        dist = np.hypot(rel[:, 0], rel[:, 1])
        unit = np.where(dist[:, None] > 1e-12, rel / np.maximum(dist, 1e-12)[:, None], [1.0, 0.0])
        out.append(others + radius * unit)
        # circles with the polygon's edges
        f = a[:, None, :] - others[None, :, :]  # (3, M, 2)
        qa = length2[:, None]
        qb = 2.0 * (f * ab[:, None, :]).sum(-1)
        qc = (f**2).sum(-1) - radius**2
        disc = qb**2 - 4.0 * qa * qc
        real = disc >= 0
        root = np.sqrt(np.where(real, disc, 0.0))
        for sign in (-1.0, 1.0):
            s = (-qb + sign * root) / (2.0 * qa)
            hit = real & (s >= 0) & (s <= 1)
            e, m = np.nonzero(hit)
            out.append(a[e] + s[e, m][:, None] * ab[e])
        # circles with each other
        if len(others) > 1:
            i, j = np.triu_indices(len(others), 1)
            dq = others[j] - others[i]
            dd = np.hypot(dq[:, 0], dq[:, 1])
            meet = (dd > 1e-12) & (dd < 2.0 * radius)
            i, j, dq, dd = i[meet], j[meet], dq[meet], dd[meet]
            h = np.sqrt(np.maximum(radius**2 - (dd / 2.0) ** 2, 0.0))
            mid = others[i] + dq / 2.0
            perp = np.column_stack([-dq[:, 1], dq[:, 0]]) / dd[:, None]
            out.append(mid + h[:, None] * perp)
            out.append(mid - h[:, None] * perp)
    return np.vstack(out)
