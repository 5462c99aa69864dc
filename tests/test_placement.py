"""Where followers place themselves (covernet/placement.py), the zones' counting rule, and the
plan that the separation can reach: properties over random maps of every family."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SQUARE
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from covernet import geometry, placement
from covernet.law import FleetLaw, FollowerLaw
from covernet.mapgen import FAMILIES, random_map
from covernet.network import build_network
from covernet.placement import place, ranks, ranks_from_in_neighbours, shrunk_simplex
from covernet.planning import ZONE_REGENERATED, plan
from covernet.regeneration import Regenerator
from covernet.separation import SeparationParams, clearance_of
from covernet.targets import Targets
from covernet.zones import TargetIndex

EPS = 1e-3
CLEAR = clearance_of(SeparationParams())  # 1.4 m, as the default mission's
NET = build_network(SQUARE, [0.0, 0.0], 3, altitude_m=10.0)
MAPS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _map(family: str, seed: int) -> Targets:
    return random_map(family, seed, SQUARE, np.zeros(2))


# --- the counting rule ------------------------------------------------------------------------------


def test_a_target_on_a_face_or_a_vertex_counts_for_no_zone() -> None:
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    pts = np.array([[3.0, 3.0], [5.0, 0.0], [0.0, 0.0], [5.0, 5.0], [0.005, 4.0], [0.02, 4.0]])
    counted = geometry.counted(geometry.barycentric_in(pts, tri), EPS)
    # inside; on an edge; on a vertex; on the hypotenuse; within eps of a face; just beyond
    assert counted.tolist() == [True, False, False, False, False, True]
    assert geometry.counted(geometry.barycentric_in(pts[:1], tri), 0.0).all()  # eps = 0: strictly inside


@MAPS
@given(seed=st.integers(0, 10_000))
def test_a_sparse_map_plans_no_two_followers_on_one_point(seed: int) -> None:
    """A zone holding one target makes it its follower's point, a vertex of its children's
    zones: they never count it, so none plans on it, and every weight is at least eps."""
    targets = _map("sparse", seed)
    p = plan(NET, targets, epsilon=EPS)
    assert pdist(p.desired_positions[:, :2]).min() > 1e-6
    assert p.min_desired_weight >= EPS - 1e-12
    zones = p.desired_zones()[..., :2]
    first = NET.first_follower
    for row in range(len(zones)):
        lam = geometry.barycentric_in(p.desired_positions[first - 1 + row, :2], zones[row])[0]
        assert (lam >= EPS - 1e-9).all()  # strictly inside its zone


def test_the_issue_s_single_target_zone() -> None:
    """One target alone in a layer-1 zone: before, its three children all planned on it with
    weights (0, 0, 1) and zone state ok."""
    targets = Targets([[10.0, -30.0, 0.0], [-20.0, 25.0, 0.0], [30.0, 30.0, 0.0]], [1.0, 1.0, 1.0])
    p = plan(NET, targets, epsilon=EPS)
    assert p.position(6)[:2] == pytest.approx([10.0, -30.0])  # layer 1 of sector 1 sits on it
    children = [int(c) + NET.first_follower for c in NET.children[0]]
    for child in children:
        row = child - NET.first_follower
        assert p.zone_state[row] == ZONE_REGENERATED
        assert p.regeneration_reason(row) == "targets only on the zone's boundary (1 there)"
        assert np.hypot(*(p.position(child)[:2] - [10.0, -30.0])) > 0.1
    assert p.min_desired_weight >= EPS


# --- place() ---------------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    count=st.integers(0, 6),
)
def test_the_placement_is_the_nearest_clear_point_of_the_zone(seed: int, count: int) -> None:
    """Against a fine grid search: no clear point of the shrunk zone is nearer the goal."""
    rng = np.random.default_rng(seed)
    zone = rng.uniform(-4, 4, (3, 2))
    if geometry.frame_of(zone) is None or geometry.simplex_volume(zone) < 1.0:
        return
    goal = rng.dirichlet(np.ones(3)) @ zone
    others = goal + rng.normal(0, 1.2, (count, 2))
    got = place(goal, zone, EPS, others, 1.4)
    poly = shrunk_simplex(zone, EPS)
    u, v = np.meshgrid(np.linspace(0, 1, 161), np.linspace(0, 1, 161))
    keep = u + v <= 1
    grid = np.column_stack([1 - u[keep] - v[keep], u[keep], v[keep]]) @ poly
    clear = np.ones(len(grid), bool)
    for o in others:
        clear &= np.hypot(*(grid - o).T) >= 1.4
    if got.state == placement.PLACED_BLOCKED:
        assert not clear.any() or np.hypot(*(grid[clear] - goal).T).min() > 0  # a grid artefact at most
        best = max(float(np.hypot(*(others - g).T).min()) for g in grid)
        assert got.nearest_m >= best - 0.02  # the farthest point from them, to the grid's step
        return
    lam = geometry.barycentric_in(got.point, zone)[0]
    assert (lam >= EPS - 1e-9).all()
    if len(others):
        assert np.hypot(*(others - got.point).T).min() >= 1.4 - 1e-9
    if clear.any():
        assert np.hypot(*(got.point - goal)) <= np.hypot(*(grid[clear] - goal).T).min() + 1e-9
    if got.state == placement.PLACED_CLEAR and (geometry.barycentric_in(goal, zone)[0] >= EPS).all():
        assert np.allclose(got.point, goal)  # the goal itself where it is clear and in bounds


def test_ranks_are_layer_then_id_and_the_bridges_derive_the_same() -> None:
    r = ranks(NET)
    assert sorted(r[1:].tolist()) == list(range(1, NET.n_agents + 1))
    key = sorted(range(1, NET.n_agents + 1), key=lambda a: (NET.layer[a], a))
    assert [int(r[a]) for a in key] == list(range(1, NET.n_agents + 1))
    derived = ranks_from_in_neighbours(
        {a: NET.neighbours_of(a) if a >= NET.first_follower else () for a in key}
    )
    assert sorted(derived, key=derived.get) == key


# --- the plan the separation can reach ---------------------------------------------------------------


@MAPS
@given(family=st.sampled_from(FAMILIES), seed=st.integers(0, 10_000))
def test_the_plan_keeps_every_pair_apart_unless_it_says_so(family: str, seed: int) -> None:
    targets = _map(family, seed)
    p = plan(NET, targets, epsilon=EPS, clearance=CLEAR)
    assert p.min_desired_weight >= EPS - 1e-9
    d = pdist(p.desired_positions[:, :2])
    blocked = (p.placement == placement.PLACED_BLOCKED).any()
    if not blocked:
        assert d.min() >= CLEAR.clear_m - 1e-9
    pushed = p.placement == placement.PLACED_PUSHED
    assert (p.nearest_m[pushed] >= CLEAR.clear_m - 1e-9).all()


@MAPS
@given(family=st.sampled_from(FAMILIES), seed=st.integers(0, 10_000))
def test_where_algorithm_1_keeps_the_distance_nothing_changes(family: str, seed: int) -> None:
    targets = _map(family, seed)
    own = plan(NET, targets, epsilon=EPS)
    kept = plan(NET, targets, epsilon=EPS, clearance=CLEAR)
    if pdist(own.desired_positions[:, :2]).min() >= CLEAR.clear_m:
        np.testing.assert_array_equal(kept.desired_positions, own.desired_positions)
        np.testing.assert_array_equal(kept.desired_weights, own.desired_weights)
        assert (kept.placement == placement.PLACED_CLEAR).all()
    else:
        assert (kept.placement != placement.PLACED_CLEAR).any()


def _fleet_law(targets: Targets) -> FleetLaw:
    pts = targets.positions[:, :2]
    return FleetLaw(
        NET, TargetIndex(pts, targets.intensity), Regenerator(pts, targets.intensity), EPS, "weighted", CLEAR
    )


@MAPS
@given(family=st.sampled_from(FAMILIES), seed=st.integers(0, 10_000))
def test_the_plan_is_the_flight_s_fixed_point(family: str, seed: int) -> None:
    """With every agent at its planned point and at rest, the in-flight law, which knows only
    in-neighbours, its zone's targets and what the proximity sensor reports, decides exactly
    the plan: the fleet has nowhere else to go."""
    targets = _map(family, seed)
    p = plan(NET, targets, epsilon=EPS, clearance=CLEAR)
    moved = np.hypot(*(p.desired_positions[NET.first_follower - 1 :, :2] - p.centroid_positions[:, :2]).T)
    if (p.placement == placement.PLACED_BLOCKED).any() or not all(CLEAR.confirmed(m) for m in moved):
        return  # the plan says so (gcs plan's warnings)
    setpoints, weights, _, _ = _fleet_law(targets).decide(p.desired_positions.copy(), NET.leader_positions)
    np.testing.assert_allclose(setpoints, p.desired_positions, atol=1e-6)
    np.testing.assert_allclose(weights, p.desired_weights, atol=1e-7)


def test_a_follower_alone_decides_its_planned_point_from_what_it_knows() -> None:
    """What a bridge runs (FollowerLaw, one follower, the earlier agents its sensor reports)
    agrees with the plan where the plan pushed a follower clear of an earlier one."""
    targets = _map("clusters", 0)
    p = plan(NET, targets, epsilon=EPS, clearance=CLEAR)
    rank = ranks(NET)
    pushed = np.flatnonzero(p.placement == placement.PLACED_PUSHED)
    assert len(pushed) >= 5
    pts = targets.positions[:, :2]
    for row in pushed:
        agent = NET.first_follower + int(row)
        nbrs = p.desired_positions[NET.in_neighbours[row] - 1]
        me = p.position(agent)[:2]
        seen = [
            j
            for j in range(1, NET.n_agents + 1)
            if rank[j] < rank[agent] and np.hypot(*(p.position(j)[:2] - me)) <= CLEAR.near_m
        ]
        earlier = np.vstack([nbrs[:, :2], p.desired_positions[np.array(seen) - 1, :2]])
        law = FollowerLaw(2, EPS, "osqp", "weighted", CLEAR.clear_m, CLEAR.reach_m)
        d = law.decide(nbrs, pts, targets.intensity, Regenerator(pts, targets.intensity), None, earlier)
        assert d.placement == placement.PLACED_PUSHED
        np.testing.assert_allclose(d.setpoint, p.position(agent), atol=1e-6)
