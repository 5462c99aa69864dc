"""The in-flight law: from in-neighbours' actual positions and observed targets to a setpoint.

For one follower (:class:`FollowerLaw`, what a bridge runs, OSQP warm-started) and for a whole
fleet at once (:class:`FleetLaw`, batched numpy, what the dry run runs). Both go: zone = simplex
of the in-neighbours' actual positions -> the targets that count for it, each with its share
(:func:`covernet.geometry.membership`) -> their mass centroid, with the regenerated targets'
making up a zone's shortfall of one target's worth
(:func:`covernet.zones.blend_regeneration`) -> weights by the QP -> setpoint ``sum_j w_j r_j``; with a clearance, a setpoint too near
an agent ranked before the follower is replaced by its placement (:mod:`covernet.placement`),
exactly as the planner places it. A degenerate zone (coincident or collinear neighbours, as at
take-off from a grid) keeps the follower's last weights (equal weights before the first
decision), so the setpoint is always finite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covernet import geometry, placement
from covernet.network import Network
from covernet.regeneration import Regenerator
from covernet.states import ZoneState
from covernet.weights import WeightQP, closed_form_single, closed_form_weights
from covernet.zones import TargetIndex, blend_regeneration, centroid_weight

STATE_OK = 0
STATE_REGENERATED = 1
STATE_DEGENERATE = 2
STATE_EMPTY = 3


STATE_NAMES = {
    STATE_OK: ZoneState.OK,
    STATE_REGENERATED: ZoneState.REGENERATED,
    STATE_DEGENERATE: ZoneState.DEGENERATE,
    STATE_EMPTY: ZoneState.EMPTY,
}


@dataclass(frozen=True)
class Decision:
    """One follower's decision.

    Attributes:
        weights: ``(n+1,)`` in in-neighbour order.
        setpoint: ``(3,)`` map frame, metres.
        zone_count: observed targets that count for the zone (0 when regenerated or degenerate).
        state: one of the ``STATE_*`` codes.
        centroid: ``(n,)`` the centroid the weights were fitted to (NaN if none).
        solver_ok: False when OSQP failed or disagreed with the closed form, which then stood in.
        placement: a :mod:`covernet.placement` code: ``PLACED_CLEAR`` unless the setpoint was
            moved clear of an agent ranked before the follower.
    """

    weights: np.ndarray
    setpoint: np.ndarray
    zone_count: int
    state: int
    centroid: np.ndarray
    solver_ok: bool = True
    placement: int = placement.PLACED_CLEAR
    #: the counted targets' worth (their :func:`covernet.geometry.membership` shares' sum): under
    #: 1 the regeneration makes up the rest, so the follower needs it
    share: float = 0.0


class FollowerLaw:
    """One follower's law.

    Args:
        dim: ``n``.
        epsilon: lower bound on the weights.
        solver: ``"osqp"`` (warm-started QP, cross-checked by the closed form) or ``"closed"``.
            Either way, when the centroid's barycentric coordinates are all >= eps no constraint
            binds and they are the QP's optimum exactly; the solver runs only when one binds.
        normalization: the centroid's form, ``"weighted"`` or ``"count"`` (the mission's, as
            the plan's).
        clear_m: keep the setpoint this far from the agents ranked before the follower (the
            plan's clearance; None: no placement), of those within ``reach_m`` of its centroid.
    """

    def __init__(
        self,
        dim: int,
        epsilon: float,
        solver: str = "osqp",
        normalization: str = "weighted",
        clear_m: float | None = None,
        reach_m: float = placement.Clearance(1.0).reach_m,
    ) -> None:
        if solver not in ("osqp", "closed"):
            raise ValueError("solver must be 'osqp' or 'closed'")
        if normalization not in ("weighted", "count"):
            raise ValueError("normalization must be 'weighted' or 'count'")
        self.normalization = normalization
        self.clear_m = clear_m if dim == 2 else None
        self.reach_m = reach_m
        self.dim = dim
        self.epsilon = float(epsilon)
        self.solver = solver
        self._qp = WeightQP(dim, epsilon) if solver == "osqp" else None
        self.weights = np.full(dim + 1, 1.0 / (dim + 1))
        self.setpoint = np.zeros(3)
        self.qp_solves = 0

    def decide(
        self,
        neighbours: np.ndarray,
        points: np.ndarray,
        intensity: np.ndarray,
        regenerator: Regenerator | None = None,
        own_position: np.ndarray | None = None,
        earlier_xy: np.ndarray | None = None,
        regenerated: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Decision:
        """Decide the setpoint.

        Args:
            neighbours: ``(n+1, 3)`` in-neighbours' actual positions, map frame, in-neighbour
                order.
            points: ``(K, n)`` observed targets (zone-test coordinates); those outside the
                zone are ignored, so a sensor may answer a larger region.
            intensity: ``(K,)``.
            regenerator: regenerates the zone's targets where they come to under one target's
                worth (the dry run's; a bridge passes ``regenerated`` instead).
            own_position: ``(3,)`` the follower's position, held when a neighbour's position is
                not finite (without it the last setpoint is held).
            earlier_xy: ``(M, 2)`` the agents ranked before this follower that it knows of (its
                in-neighbours and what its proximity sensor reports), for the placement.
            regenerated: the sensor's regenerated targets of this zone, ``(L, n)`` points and
                ``(L,)`` intensities, for when no ``regenerator`` is given. Without either a zone
                that counts nothing keeps the last weights (``STATE_EMPTY``), and one that counts
                under one target's worth uses what it counts.
        """
        neighbours = np.asarray(neighbours, dtype=float)
        zone = neighbours[:, : self.dim]
        nan = np.full(self.dim, np.nan)
        if not np.isfinite(neighbours).all():
            # garbage from a neighbour: hold where the follower is, else its last setpoint
            own = None if own_position is None else np.asarray(own_position, dtype=float)
            hold = own if own is not None and np.isfinite(own).all() else self.setpoint
            return Decision(self.weights.copy(), hold.copy(), 0, STATE_DEGENERATE, nan)
        frame = geometry.frame_of(zone)
        if frame is None:
            return self._remember(
                Decision(self.weights.copy(), self.weights @ neighbours, 0, STATE_DEGENERATE, nan)
            )
        origin, inverse = frame
        pts = np.asarray(points, dtype=float).reshape(-1, self.dim)
        tail = (pts - origin) @ inverse.T
        share = geometry.membership(np.column_stack([1.0 - tail.sum(axis=1), tail]), self.epsilon)
        inside = share > 0.0
        count = int(np.count_nonzero(inside))
        worth = float(share[inside].sum())
        centroid = nan
        weight = 0.0
        if count:
            t = np.asarray(intensity, dtype=float)[inside] * share[inside]
            weight = float(centroid_weight(np.array([t.sum()]), np.array([worth]), self.normalization)[0])
            centroid = t @ pts[inside] / weight
        state = STATE_OK
        if worth < 1.0:
            regen = None
            if regenerator is not None:
                regen = regenerator.centroids(zone[None])[0]
            elif regenerated is not None and len(regenerated[1]):
                r_pts = np.asarray(regenerated[0], dtype=float).reshape(-1, self.dim)
                r_int = np.asarray(regenerated[1], dtype=float)
                regen = r_int @ r_pts / r_int.sum()
            if regen is not None:
                centroid = blend_regeneration(
                    centroid[None], np.array([weight]), np.array([worth]), regen[None]
                )[0]
                state = STATE_OK if count else STATE_REGENERATED
            elif not count:
                return self._remember(
                    Decision(self.weights.copy(), self.weights @ neighbours, 0, STATE_EMPTY, nan)
                )
        solver_ok = True
        origin, inverse = frame
        tail = inverse @ (centroid - origin)
        interior = np.concatenate([[1.0 - tail.sum()], tail])
        if (interior >= self.epsilon).all():
            # no constraint binds: the QP's optimum is the barycentric coordinates, exactly
            w = interior
        elif self._qp is not None:
            w, solver_ok = self._qp.solve(zone, centroid, frame)
            self.qp_solves += 1
        else:
            w = closed_form_single(zone, centroid, self.epsilon, frame)
        placed = placement.PLACED_CLEAR
        if self.clear_m is not None and earlier_xy is not None and len(earlier_xy):
            spot = w @ zone
            others = np.asarray(earlier_xy, dtype=float).reshape(-1, 2)
            others = others[((others - centroid) ** 2).sum(axis=1) <= self.reach_m**2]
            if (((others - spot) ** 2).sum(axis=1) < self.clear_m**2).any():
                where = placement.place(centroid, zone, self.epsilon, others, self.clear_m)
                placed = where.state
                tail = inverse @ (where.point - origin)
                w = np.clip(np.concatenate([[1.0 - tail.sum()], tail]), self.epsilon, None)
                w /= w.sum()
        self.weights = w
        return self._remember(
            Decision(w.copy(), w @ neighbours, count, state, centroid, solver_ok, placed, worth)
        )

    def _remember(self, decision: Decision) -> Decision:
        self.setpoint = decision.setpoint.copy()
        return decision

    @property
    def disagreements(self) -> int:
        """Decisions where OSQP's answer was replaced by the closed form."""
        return self._qp.replaced if self._qp is not None else 0


class FleetLaw:
    """Every follower's law at once, against the world's targets (the dry run's sensor).

    Args:
        network: the coverage network.
        index: the world's targets, indexed in zone-test coordinates.
        regenerator: regenerates targets for empty zones.
        epsilon: lower bound on the weights.
        normalization: the centroid's form (``"weighted"`` or ``"count"``).
        clearance: place each follower clear of the agents ranked before it that it can know of
            (its in-neighbours, and those its sensor reports within ``near_m`` of it) within
            ``reach_m`` of its zone's centroid, as the plan does; None: no
            placement.
    """

    def __init__(
        self,
        network: Network,
        index: TargetIndex,
        regenerator: Regenerator,
        epsilon: float,
        normalization: str = "weighted",
        clearance: placement.Clearance | None = None,
    ) -> None:
        self.network = network
        self.index = index
        self.regenerator = regenerator
        self.epsilon = float(epsilon)
        self.normalization = normalization
        self.clearance = clearance if network.dim == 2 else None
        self.rank = placement.ranks(network)
        k = network.dim + 1
        self.weights = np.full((len(network.in_neighbours), k), 1.0 / k)
        self.placement = np.zeros(len(network.in_neighbours), dtype=np.int8)
        self._last = np.zeros((len(network.in_neighbours), 3))

    def decide(
        self, positions: np.ndarray, leader_setpoints: np.ndarray, velocities: np.ndarray | None = None
    ) -> tuple:
        """Decide every follower's setpoint from the fleet's actual positions.

        Args:
            positions: ``(N, 3)`` actual positions, row ``i - 1`` agent ``i``.
            leader_setpoints: ``(N_B + 1, 3)`` the leaders' fixed targets.
            velocities: ``(N, 3)`` actual velocities (the proximity sensor reports them; the
                placement keeps clear of where earlier agents are going); None: at rest.

        Returns:
            ``setpoints`` ``(N, 3)``, ``weights`` ``(N_F, n+1)``, ``zone_count`` ``(N_F,)`` and
            ``state`` ``(N_F,)`` codes; :attr:`placement` holds each follower's placement code.
        """
        net = self.network
        dim = net.dim
        nbr = positions[net.in_neighbours - 1]  # (F, n+1, 3)
        zones = nbr[..., :dim]
        frames = geometry.simplex_frames(zones)
        ok = frames[2]
        centroid, count, mass, share = self.index.centroids(zones, frames, self.normalization, self.epsilon)
        state = np.full(len(zones), STATE_OK, dtype=np.int8)
        short = ok & (share < 1.0)
        if short.any():
            regen = np.full_like(centroid, np.nan)
            regen[short] = self.regenerator.centroids(zones[short])
            weight = centroid_weight(mass, share, self.normalization)
            centroid[short] = blend_regeneration(centroid, weight, share, regen)[short]
        empty = ok & (count == 0)
        state[empty] = STATE_REGENERATED
        state[~ok] = STATE_DEGENERATE
        if ok.any():
            sub = tuple(part[ok] for part in frames)
            self.weights[ok] = closed_form_weights(zones[ok], centroid[ok], self.epsilon, sub)
        self.placement[:] = placement.PLACED_CLEAR
        if self.clearance is not None and ok.any():
            self._keep_clear(positions, velocities, zones, centroid, frames)
        setpoints = np.empty_like(positions)
        setpoints[: net.n_boundary + 1] = leader_setpoints
        follow = np.einsum("fk,fkc->fc", self.weights, nbr)
        blind = ~np.isfinite(nbr).all(axis=(1, 2))
        if blind.any():
            # a neighbour reports garbage: hold where the follower is (or its last setpoint)
            own = positions[net.n_boundary + 1 :]
            hold = np.where(np.isfinite(own), own, self._last)
            follow[blind] = hold[blind]
        self._last = np.where(np.isfinite(follow), follow, self._last)
        setpoints[net.n_boundary + 1 :] = follow
        return setpoints, self.weights.copy(), count, state

    def _keep_clear(
        self,
        positions: np.ndarray,
        velocities: np.ndarray | None,
        zones: np.ndarray,
        centroid: np.ndarray,
        frames: tuple,
    ) -> None:
        """Move the weights of the followers whose point is within the clearance of an agent
        ranked before them that they can know of to their placement (in place)."""
        net = self.network
        clear = self.clearance
        xy = positions[:, :2]
        if not np.isfinite(xy).all():
            return
        ahead = xy if velocities is None else placement.ahead(xy, velocities[:, :2])
        first = net.first_follower
        spots = np.einsum("fk,fkc->fc", self.weights, zones)
        from scipy.spatial import cKDTree  # the dry run's only: a bridge flies without scipy

        tree = cKDTree(xy)
        ahead_tree = cKDTree(ahead)
        for f, near in enumerate(ahead_tree.query_ball_point(spots, clear.clear_m)):
            me = first + f
            if not frames[2][f] or not any(self.rank[j + 1] < self.rank[me] for j in near):
                continue
            # what it knows of: its in-neighbours and what its sensor reports at rest; of those,
            # the ones within reach of its centroid
            seen = set(tree.query_ball_point(xy[me - 1], clear.near_m))
            seen.update(int(j) - 1 for j in net.in_neighbours[f])
            reach = set(ahead_tree.query_ball_point(centroid[f], clear.reach_m))
            earlier = [j for j in seen & reach if self.rank[j + 1] < self.rank[me]]
            where = placement.place(centroid[f], zones[f], self.epsilon, ahead[earlier], clear.clear_m)
            lam = geometry.barycentric(where.point[None], frames[0][f : f + 1], frames[1][f : f + 1])[0]
            lam = np.clip(lam, self.epsilon, None)
            self.weights[f] = lam / lam.sum()
            self.placement[f] = where.state
