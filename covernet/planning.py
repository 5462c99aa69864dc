"""Algorithm 1: the followers' desired positions and desired communication weights.

An oracle: it knows every target. No agent uses it in flight; flights and tests are judged
against it. Layer by layer, follower ``i``'s desired position ``p_i`` is the mass centroid of the
targets in the simplex spanned by its in-neighbours' desired positions, and its desired weights
are ``p_i``'s barycentric coordinates in that simplex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covernet import geometry
from covernet.network import Network
from covernet.regeneration import Regenerator
from covernet.targets import Targets
from covernet.zones import TargetIndex, planar

NORMALIZATIONS = ("weighted", "count")

ZONE_OK = "ok"
ZONE_REGENERATED = "regenerated"
ZONE_DEGENERATE = "degenerate"


@dataclass(frozen=True)
class Plan:
    """Algorithm 1's result.

    Attributes:
        network: the network planned on.
        desired_positions: ``(N, 3)`` map frame, metres; row ``i - 1`` is agent ``i``.
        desired_weights: ``(N_F, n+1)`` in the order of ``network.in_neighbours``.
        zone_counts: ``(N_F,)`` targets in each follower's desired zone.
        zone_state: ``(N_F,)`` ``"ok"``, ``"regenerated"`` (the zone held no target) or
            ``"degenerate"`` (a flat zone: the vertex mean and equal weights stand in).
        normalization: ``"weighted"`` or ``"count"``.
    """

    network: Network
    desired_positions: np.ndarray
    desired_weights: np.ndarray
    zone_counts: np.ndarray
    zone_state: np.ndarray
    normalization: str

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
) -> Plan:
    """Run Algorithm 1.

    Args:
        network: the coverage network (its leader positions are the leaders' desired ones).
        targets: the target set (for n = 2 only x, y enter the zone test and the centroid).
        normalization: ``"weighted"`` (``sum T d / sum T``, DESIGN.md) or ``"count"``
            (``sum T d / |D|``, the paper's formula as printed).
        sigma_m, resolution: of the regeneration for an empty zone.
        index: a prebuilt :class:`TargetIndex` over the planar targets, to share with a caller.

    Returns:
        The :class:`Plan`. For n = 2 each follower's altitude is the weighted altitude of its
        in-neighbours, so a fleet of leaders at one altitude plans at that altitude.

    A follower's desired position strictly inside its zone splits the zone into its children,
    so each target of the zone descends to the children whose closed simplex holds it, with its
    barycentric coordinates updated in closed form; every layer costs one pass over the
    targets. Children of a desired position on or outside its zone (count normalization) are
    searched directly.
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
    state = np.full(n_f, ZONE_OK, dtype=object)

    def zones_of(rows: np.ndarray) -> np.ndarray:
        return desired[network.in_neighbours[rows] - 1]

    rows = network.layer_rows(1)
    nbr_pos = zones_of(rows)
    frames = geometry.simplex_frames(nbr_pos[..., :dim])
    hits = index.query(nbr_pos[..., :dim], frames)
    owner, tidx, coords = hits.owner, hits.index, hits.coords
    for layer in range(1, network.n_layers + 1):
        z = len(rows)
        origin, inverse, ok = frames
        t = inten[tidx]
        mass = np.bincount(owner, weights=t, minlength=z)
        count = np.bincount(owner, minlength=z)
        moment = np.column_stack(
            [np.bincount(owner, weights=t * pts[tidx, a], minlength=z) for a in range(dim)]
        )
        denom = mass if normalization == "weighted" else count.astype(float)
        centroid = np.full((z, dim), np.nan)
        has = count > 0
        centroid[has] = moment[has] / denom[has, None]
        empty = ~has & ok
        if empty.any():
            if regen is None:
                regen = Regenerator(pts, inten, sigma_m, resolution)
            centroid[empty] = regen.centroids(nbr_pos[empty][..., :dim])
        w = np.full((z, k), 1.0 / k)
        if ok.any():
            w[ok] = geometry.barycentric(centroid[ok], origin[ok], inverse[ok])
        position = np.einsum("zk,zkc->zc", w, nbr_pos)
        position[ok, :dim] = centroid[ok]
        desired[first + rows - 1] = position
        weights[rows] = w
        counts[rows] = np.where(ok, count, 0)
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
    return Plan(network, desired, weights, counts, state, normalization)


def plan_direct(network: Network, targets: Targets, normalization: str = "weighted") -> Plan:
    """Algorithm 1 written plainly, one follower at a time, for tests (no regeneration).

    Raises:
        ValueError: if a desired zone holds no target.
    """
    dim = network.dim
    pts = planar(targets.positions, dim)
    t = targets.intensity
    desired = np.zeros((network.n_agents, 3))
    desired[: network.n_boundary + 1] = network.leader_positions
    n_f = len(network.in_neighbours)
    weights = np.zeros((n_f, dim + 1))
    counts = np.zeros(n_f, dtype=np.int64)
    for row, nbrs in enumerate(network.in_neighbours):
        verts = desired[nbrs - 1]
        coords = geometry.barycentric_in(pts, verts[:, :dim])
        inside = geometry.inside(coords)
        if not inside.any():
            raise ValueError(f"agent {network.first_follower + row}: empty zone")
        denom = t[inside].sum() if normalization == "weighted" else inside.sum()
        p = (t[inside, None] * pts[inside]).sum(0) / denom
        w = geometry.barycentric_in(p[None], verts[:, :dim])[0]
        desired[network.first_follower + row - 1] = w @ verts
        desired[network.first_follower + row - 1, :dim] = p
        weights[row] = w
        counts[row] = inside.sum()
    state = np.full(n_f, ZONE_OK, dtype=object)
    return Plan(network, desired, weights, counts, state, normalization)
