"""Algorithm 1: the followers' desired positions and desired communication weights.

An oracle: it knows every target. No agent uses it in flight; flights and tests are judged
against it. Layer by layer, follower ``i``'s desired position ``p_i`` is the mass centroid of the
targets in the simplex spanned by its in-neighbours' desired positions, and its desired weights
are ``p_i``'s barycentric coordinates in that simplex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covernet import geometry, placement
from covernet.network import Network
from covernet.placement import Clearance
from covernet.regeneration import Regenerator
from covernet.targets import Targets
from covernet.weights import closed_form_weights
from covernet.zones import TargetIndex, blend_regeneration, centroid_weight, planar

NORMALIZATIONS = ("weighted", "count")

ZONE_OK = "ok"
ZONE_REGENERATED = "regenerated"
ZONE_DEGENERATE = "degenerate"

#: Why a zone was regenerated: no target at all in its closed simplex, or targets only on its
#: boundary or its vertices (within ``epsilon`` of a face), which count for no zone.
REASON_EMPTY = "no target in the zone"
REASON_BOUNDARY = "targets only on the zone's boundary"


@dataclass(frozen=True)
class Plan:
    """Algorithm 1's result.

    Attributes:
        network: the network planned on.
        desired_positions: ``(N, 3)`` map frame, metres; row ``i - 1`` is agent ``i``.
        desired_weights: ``(N_F, n+1)`` in the order of ``network.in_neighbours``.
        zone_counts: ``(N_F,)`` targets counted in each follower's desired zone.
        zone_state: ``(N_F,)`` ``"ok"``, ``"regenerated"`` (no target counted: the Gaussian
            regeneration's centroid stands in) or ``"degenerate"`` (a flat zone: the vertex
            mean and equal weights stand in).
        normalization: ``"weighted"`` or ``"count"``.
        boundary_counts: ``(N_F,)`` targets on the zone's boundary (counted for no zone).
        centroid_positions: ``(N_F, 3)`` Algorithm 1's own point of each follower (its zone's
            centroid, in the zone), before it kept clear of the agents ranked before it.
        placement: ``(N_F,)`` :mod:`covernet.placement` codes (all ``PLACED_CLEAR`` without a
            clearance).
        nearest_agent: ``(N_F,)`` the agent ranked before each follower nearest its point (0
            when none was within the sensor's range).
        nearest_m: ``(N_F,)`` its distance, metres (inf: none).
        clearance: what the plan kept clear of, or None.
        zone_shares: ``(N_F,)`` the counted targets' worth in each zone (their
            :func:`geometry.membership` shares' sum); under 1 the zone's regeneration made up the
            rest of its centroid (0: wholly regenerated).
    """

    network: Network
    desired_positions: np.ndarray
    desired_weights: np.ndarray
    zone_counts: np.ndarray
    zone_state: np.ndarray
    normalization: str
    boundary_counts: np.ndarray | None = None
    centroid_positions: np.ndarray | None = None
    placement: np.ndarray | None = None
    nearest_agent: np.ndarray | None = None
    nearest_m: np.ndarray | None = None
    clearance: Clearance | None = None
    zone_shares: np.ndarray | None = None

    def position(self, agent_id: int) -> np.ndarray:
        """``(3,)`` desired position of one agent."""
        return self.desired_positions[agent_id - 1]

    def weights_of(self, agent_id: int) -> dict[int, float]:
        """Desired weights of a follower, keyed by in-neighbour id."""
        row = agent_id - self.network.first_follower
        nbrs = self.network.in_neighbours[row]
        return {int(j): float(w) for j, w in zip(nbrs, self.desired_weights[row], strict=True)}

    def desired_zones(self) -> np.ndarray:
        """``(N_F, n+1, 3)`` vertices of each follower's desired zone."""
        return self.desired_positions[self.network.in_neighbours - 1]

    @property
    def min_desired_weight(self) -> float:
        return float(self.desired_weights.min())

    def regeneration_reason(self, row: int) -> str:
        """Why follower row ``row``'s zone was regenerated ("" if it was not)."""
        if self.zone_state[row] != ZONE_REGENERATED:
            return ""
        boundary = 0 if self.boundary_counts is None else int(self.boundary_counts[row])
        return f"{REASON_BOUNDARY} ({boundary} there)" if boundary else REASON_EMPTY

    def partly_regenerated(self) -> np.ndarray:
        """Follower rows whose zone counts some targets but under one target's worth (its
        regeneration made up the rest of the centroid)."""
        if self.zone_shares is None:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(
            (self.zone_state == ZONE_OK) & (self.zone_shares < 1.0) & (self.zone_counts > 0)
        )


#: A desired position whose barycentric coordinates all exceed this is strictly inside its zone,
#: so its children partition the zone and targets can descend from parent to child.
STRICTLY_INSIDE = 1e-12


def plan(
    network: Network,
    targets: Targets,
    normalization: str = "weighted",
    sigma_m: float = 2.0,
    resolution: int = 6,
    index: TargetIndex | None = None,
    epsilon: float = 1e-3,
    clearance: Clearance | None = None,
) -> Plan:
    """Run Algorithm 1.

    Args:
        network: the coverage network (its leader positions are the leaders' desired ones).
        targets: the target set (for n = 2 only x, y enter the zone test and the centroid).
        normalization: ``"weighted"`` (``sum T d / sum T``, DESIGN.md) or ``"count"``
            (``sum T d / |D|``, the paper's formula as printed).
        sigma_m, resolution: of the regeneration for a zone that counts no target.
        index: a prebuilt :class:`TargetIndex` over the planar targets, to share with a caller.
        epsilon: the weights' lower bound: a target counts for a zone only where its barycentric
            coordinates there all exceed this, with the share :func:`geometry.membership` gives
            it, and every desired weight is at least this. A zone whose shares come to under
            one target's worth blends in its regeneration (:func:`zones.blend_regeneration`).
        clearance: keep every follower clear of the agents ranked before it
            (:mod:`covernet.placement`; n = 2 only); None plans Algorithm 1 alone.

    Returns:
        The :class:`Plan`. For n = 2 each follower's altitude is the weighted altitude of its
        in-neighbours, so a fleet of leaders at one altitude plans at that altitude.

    Every follower's point lies in its zone with weights >= epsilon (strictly inside), so its
    children partition its zone: each target of the zone descends to the children whose closed
    simplex holds it, with its barycentric coordinates updated in closed form, and every layer
    costs one pass over the targets.
    """
    if normalization not in NORMALIZATIONS:
        raise ValueError(f"normalization must be one of {NORMALIZATIONS}")
    dim = network.dim
    k = dim + 1
    pts = planar(targets.positions, dim)
    inten = targets.intensity
    index = index if index is not None else TargetIndex(pts, inten)
    regen: Regenerator | None = None
    first = network.first_follower
    children = network.children
    n_f = len(network.in_neighbours)
    local_of = np.full(n_f, -1, dtype=np.int64)
    desired = np.zeros((network.n_agents, 3))
    desired[: network.n_boundary + 1] = network.leader_positions
    weights = np.zeros((n_f, k))
    counts = np.zeros(n_f, dtype=np.int64)
    on_boundary = np.zeros(n_f, dtype=np.int64)
    state = np.full(n_f, ZONE_OK, dtype=object)
    own = np.zeros((n_f, 3))
    placed = np.full(n_f, placement.PLACED_CLEAR, dtype=np.int8)
    nearest = np.zeros(n_f, dtype=np.int64)
    nearest_m = np.full(n_f, np.inf)
    shares = np.zeros(n_f)
    clear = clearance if clearance is not None and dim == 2 else None

    def zones_of(rows: np.ndarray) -> np.ndarray:
        return desired[network.in_neighbours[rows] - 1]

    rows = network.layer_rows(1)
    nbr_pos = zones_of(rows)
    frames = geometry.simplex_frames(nbr_pos[..., :dim])
    hits = index.query(nbr_pos[..., :dim], frames)
    owner, tidx, coords = hits.owner, hits.index, hits.coords
    for layer in range(1, network.n_layers + 1):
        z = len(rows)
        ok = frames[2]
        share = geometry.membership(coords, epsilon)
        mine = share > 0.0
        o_c, t_c, s_c = owner[mine], tidx[mine], share[mine]
        t = inten[t_c] * s_c
        mass = np.bincount(o_c, weights=t, minlength=z)
        count = np.bincount(o_c, minlength=z)
        worth = np.bincount(o_c, weights=s_c, minlength=z)
        closed = np.bincount(owner, minlength=z)
        moment = np.column_stack([np.bincount(o_c, weights=t * pts[t_c, a], minlength=z) for a in range(dim)])
        denom = centroid_weight(mass, worth, normalization)
        centroid = np.full((z, dim), np.nan)
        has = count > 0
        centroid[has] = moment[has] / denom[has, None]
        empty = ~has & ok
        short = ok & (worth < 1.0)
        if short.any():
            if regen is None:
                regen = Regenerator(pts, inten, sigma_m, resolution)
            regenerated = np.full_like(centroid, np.nan)
            regenerated[short] = regen.centroids(nbr_pos[short][..., :dim])
            centroid[short] = blend_regeneration(centroid, denom, worth, regenerated)[short]
        w = np.full((z, k), 1.0 / k)
        if ok.any():
            # the count form's point may lie outside the zone: the weight QP's projection
            # onto the weights >= epsilon is what a follower flies to
            sub = tuple(f[ok] for f in frames)
            w[ok] = closed_form_weights(nbr_pos[ok][..., :dim], centroid[ok], epsilon, sub)
        position = np.einsum("zk,zkc->zc", w, nbr_pos)
        own[rows] = position
        if clear is not None:
            _keep_clear(
                network,
                rows,
                ok,
                nbr_pos,
                centroid,
                w,
                position,
                desired,
                epsilon,
                clear,
                placed,
                nearest,
                nearest_m,
            )
        desired[first + rows - 1] = position
        weights[rows] = w
        counts[rows] = np.where(ok, count, 0)
        shares[rows] = np.where(ok, worth, 0.0)
        on_boundary[rows] = np.where(ok, closed - count, 0)
        state[rows[empty]] = ZONE_REGENERATED
        state[rows[~ok]] = ZONE_DEGENERATE
        if layer == network.n_layers:
            break
        next_rows = network.layer_rows(layer + 1)
        local_of[next_rows] = np.arange(len(next_rows))
        nbr_pos = zones_of(next_rows)
        frames = geometry.simplex_frames(nbr_pos[..., :dim])
        good = ok & (w > STRICTLY_INSIDE).all(axis=1)
        # descend: a target with coordinates b in a zone split at p (coordinates pi) lies in
        # child j (vertex j replaced by p) iff b_j/pi_j <= b_i/pi_i for every i (within tol)
        if good.all():
            o, b, t_i = owner, coords, tidx
        else:
            keep = good[owner]
            o, b, t_i = owner[keep], coords[keep], tidx[keep]
        pi = w[o]
        ratio = b / pi
        slack = ratio + geometry.INSIDE_TOL / pi
        bound = slack[:, 0].copy()
        for j in range(1, k):
            np.minimum(bound, slack[:, j], out=bound)
        e_rows, slot = np.nonzero(ratio <= bound[:, None])
        r_sel = ratio[e_rows, slot]
        if len(e_rows) == len(o):  # no target on a shared face: one child each, in order
            new_coords = b - pi * r_sel[:, None]
        else:
            new_coords = b[e_rows] - pi[e_rows] * r_sel[:, None]
        new_coords[np.arange(len(slot)), slot] = r_sel
        new_owner = local_of[children[rows[o[e_rows]], slot]]
        parts = [(new_owner, t_i[e_rows] if len(e_rows) != len(o) else t_i, new_coords)]
        if not good.all():
            direct = local_of[children[rows[~good]].ravel()]
            sub = tuple(f[direct] for f in frames)
            hit = index.query(nbr_pos[direct][..., :dim], sub)
            parts.append((direct[hit.owner], hit.index, hit.coords))
        owner = np.concatenate([p[0] for p in parts])
        tidx = np.concatenate([p[1] for p in parts])
        coords = np.concatenate([p[2] for p in parts])
        rows = next_rows
    return Plan(
        network,
        desired,
        weights,
        counts,
        state,
        normalization,
        on_boundary,
        own,
        placed,
        nearest,
        nearest_m,
        clear,
        shares,
    )


def _keep_clear(
    network: Network,
    rows: np.ndarray,
    ok: np.ndarray,
    nbr_pos: np.ndarray,
    centroid: np.ndarray,
    w: np.ndarray,
    position: np.ndarray,
    desired: np.ndarray,
    epsilon: float,
    clear: Clearance,
    placed: np.ndarray,
    nearest: np.ndarray,
    nearest_m: np.ndarray,
) -> None:
    """Place one layer's followers (rows ``rows``, in id order) clear of the agents ranked before
    them (the leaders, every earlier layer and this layer's lower ids) within ``reach_m`` of each
    one's centroid, as in flight. Updates ``w`` and ``position`` (this layer's, ``(Z, n+1)`` and
    ``(Z, 3)``) and the placement records in place."""
    first = network.first_follower
    layer = int(network.layer[first + rows[0]])
    earlier_rows = np.flatnonzero(network.layer[first:] < layer)
    before = np.concatenate([np.arange(network.n_boundary + 1), first - 1 + earlier_rows])
    from scipy.spatial import cKDTree  # the planner's only: a bridge flies without scipy

    tree = cKDTree(desired[before, :2])
    layer_xy = np.zeros((0, 2))
    layer_ids: list[int] = []
    for z, row in enumerate(rows):
        if ok[z]:
            goal = centroid[z]
            near = np.array(tree.query_ball_point(goal, clear.reach_m), dtype=np.int64)
            near_layer = np.flatnonzero(np.hypot(*(layer_xy - goal).T) <= clear.reach_m)
            others = np.vstack([desired[before[near], :2], layer_xy[near_layer]])
            who = np.concatenate([before[near] + 1, np.asarray(layer_ids, dtype=np.int64)[near_layer]])
            result = placement.place(goal, nbr_pos[z, :, :2], epsilon, others, clear.clear_m)
            if result.state != placement.PLACED_CLEAR:
                frame = geometry.frame_of(nbr_pos[z, :, :2])
                lam = geometry.barycentric(result.point[None], frame[0][None], frame[1][None])[0]
                w[z] = np.clip(lam, epsilon, None) / np.clip(lam, epsilon, None).sum()
                position[z] = w[z] @ nbr_pos[z]
                position[z, :2] = result.point
            placed[row] = result.state
            if result.nearest >= 0:
                nearest[row] = int(who[result.nearest])
                nearest_m[row] = result.nearest_m
        layer_xy = np.vstack([layer_xy, position[z, :2]])
        layer_ids.append(first + int(row))


def plan_direct(
    network: Network,
    targets: Targets,
    normalization: str = "weighted",
    epsilon: float = 1e-3,
    sigma_m: float = 2.0,
    resolution: int = 6,
) -> Plan:
    """Algorithm 1 written plainly, one follower at a time, for tests (no clearance): each
    target counts for a zone with its :func:`geometry.membership` share, a zone short of one
    target's worth takes the rest from its regeneration's centroid, and a point outside the
    weights' bounds (the count form) is projected onto them.

    Raises:
        ValueError: if a desired zone counts no target at all.
    """
    dim = network.dim
    pts = planar(targets.positions, dim)
    t = targets.intensity
    desired = np.zeros((network.n_agents, 3))
    desired[: network.n_boundary + 1] = network.leader_positions
    n_f = len(network.in_neighbours)
    weights = np.zeros((n_f, dim + 1))
    counts = np.zeros(n_f, dtype=np.int64)
    shares = np.zeros(n_f)
    regen = Regenerator(pts, t, sigma_m, resolution)
    for row, nbrs in enumerate(network.in_neighbours):
        verts = desired[nbrs - 1]
        coords = geometry.barycentric_in(pts, verts[:, :dim])
        share = geometry.membership(coords, epsilon)
        inside = share > 0.0
        if not inside.any():
            raise ValueError(f"agent {network.first_follower + row}: empty zone")
        mass = t * share
        worth = share.sum()
        denom = mass.sum() if normalization == "weighted" else worth
        p = (mass[:, None] * pts).sum(0) / denom
        if worth < 1.0:
            rest = 1.0 - worth
            p = (p * denom + rest * regen.centroids(verts[None, :, :dim])[0]) / (denom + rest)
        w = geometry.barycentric_in(p[None], verts[:, :dim])[0]
        if w.min() < epsilon:
            w = closed_form_weights(verts[None, :, :dim], p[None], epsilon)[0]
        desired[network.first_follower + row - 1] = w @ verts
        weights[row] = w
        counts[row] = inside.sum()
        shares[row] = worth
    state = np.full(n_f, ZONE_OK, dtype=object)
    return Plan(network, desired, weights, counts, state, normalization, zone_shares=shares)
