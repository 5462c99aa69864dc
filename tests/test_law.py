"""The in-flight law (one follower and the whole fleet) and the dry run that flies it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covernet import geometry, layout, metrics
from covernet.gains import gains_from_poles
from covernet.law import (
    STATE_DEGENERATE,
    STATE_EMPTY,
    STATE_NAMES,
    STATE_OK,
    STATE_REGENERATED,
    FleetLaw,
    FollowerLaw,
)
from covernet.network import Network
from covernet.planning import plan
from covernet.regeneration import Regenerator
from covernet.simulate import Flight, simulate
from covernet.targets import Targets, builtin
from covernet.weights import AGREEMENT, closed_form_weights
from covernet.zones import TargetIndex

pytestmark = pytest.mark.filterwarnings("ignore:The default value of raise_error:PendingDeprecationWarning")

TRI = np.array([[0.0, 0.0, 10.0], [20.0, 0.0, 10.0], [0.0, 20.0, 12.0]])


def _aspect(simplex: np.ndarray) -> float:
    """Volume over (longest edge)^n / n!: 1-ish for a fat simplex, 0 for a flat one."""
    n = simplex.shape[1]
    longest = max(np.linalg.norm(a - b) for a in simplex for b in simplex)
    return geometry.simplex_volume(simplex) * math.factorial(n) / longest**n


def _targets_in(rng: np.random.Generator, zone: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    lam = rng.dirichlet(np.ones(len(zone)), count)
    return lam @ zone[:, :2], rng.uniform(0.1, 1.0, count)


# --- one follower -----------------------------------------------------------------------------------


@pytest.mark.parametrize("solver", ["osqp", "closed"])
def test_decision_in_a_good_zone(solver: str) -> None:
    rng = np.random.default_rng(0)
    pts, inten = _targets_in(rng, TRI, 50)
    outside = np.array([[30.0, 30.0], [-5.0, 1.0]])  # a sensor may answer a larger region
    law = FollowerLaw(2, 1e-3, solver)
    d = law.decide(TRI, np.vstack([pts, outside]), np.concatenate([inten, [1.0, 1.0]]))
    assert d.state == STATE_OK and STATE_NAMES[d.state] == "ok"
    # the targets that count: those whose every barycentric coordinate exceeds epsilon, each
    # with its share (ramping in from epsilon)
    lam = geometry.barycentric_in(pts, TRI[:, :2])
    mine = geometry.counted(lam, 1e-3)
    assert 40 <= mine.sum() < 50  # a few of these 50 lie within epsilon of a face
    assert d.zone_count == mine.sum()
    share = np.clip((lam.min(axis=1) - 1e-3) / geometry.COUNT_RAMP, 0.0, 1.0)
    assert d.share == pytest.approx(share.sum()) and d.share > 1.0
    np.testing.assert_allclose(d.centroid, (share * inten) @ pts / (share * inten).sum())
    np.testing.assert_allclose(d.weights, geometry.barycentric_in(d.centroid, TRI[:, :2])[0], atol=1e-7)
    np.testing.assert_allclose(d.setpoint, d.weights @ TRI)
    np.testing.assert_allclose(d.setpoint[:2], d.centroid, atol=1e-5)
    assert d.solver_ok
    np.testing.assert_array_equal(law.weights, d.weights)
    assert law.disagreements == 0


@pytest.mark.parametrize(
    "neighbours",
    [
        [[5.0, 5.0, 10.0]] * 3,  # coincident, as when stacked
        [[5.0, 5.0, 10.0], [5.0, 5.0, 12.0], [5.0, 5.0, 14.0]],  # stacked at different heights
        [[0.0, 0.0, 10.0], [10.0, 10.0, 10.0], [20.0, 20.0, 10.0]],  # collinear
        [[0.0, 0.0, 10.0], [10.0, 0.0, 10.0], [10.0, 0.0, 10.0]],  # two coincide
    ],
    ids=["coincident", "stacked", "collinear", "two-coincide"],
)
@pytest.mark.parametrize("solver", ["osqp", "closed"])
def test_degenerate_zone_gives_a_finite_setpoint(neighbours: list, solver: str) -> None:
    nbr = np.array(neighbours)
    pts = np.array([[5.0, 5.0], [1.0, 1.0], [7.0, 3.0]])
    law = FollowerLaw(2, 1e-3, solver)
    regen = Regenerator(pts, np.ones(3))
    for reg in (None, regen):
        d = law.decide(nbr, pts, np.ones(3), reg)
        assert d.state == STATE_DEGENERATE
        assert np.isfinite(d.setpoint).all() and np.isfinite(d.weights).all()
        np.testing.assert_allclose(d.weights, [1 / 3] * 3)  # equal weights before any decision
        np.testing.assert_allclose(d.setpoint, nbr.mean(0))
        assert d.zone_count == 0
    # after a good decision, a degenerate zone keeps those weights
    good = law.decide(TRI, np.array([[4.0, 3.0]]), np.ones(1))
    d = law.decide(nbr, pts, np.ones(3), regen)
    assert d.state == STATE_DEGENERATE
    np.testing.assert_array_equal(d.weights, good.weights)
    np.testing.assert_allclose(d.setpoint, good.weights @ nbr)
    assert not np.isnan(d.setpoint).any()


def test_non_finite_neighbour_is_degenerate() -> None:
    law = FollowerLaw(2, 1e-3)
    nbr = TRI.copy()
    nbr[1, 0] = np.nan
    d = law.decide(nbr, np.array([[4.0, 3.0]]), np.ones(1))
    assert d.state == STATE_DEGENERATE
    np.testing.assert_allclose(d.weights, [1 / 3] * 3)


@pytest.mark.parametrize("solver", ["osqp", "closed"])
def test_empty_zone_without_regenerator_keeps_the_last_weights(solver: str) -> None:
    law = FollowerLaw(2, 1e-3, solver)
    first = law.decide(TRI, np.array([[4.0, 3.0], [2.0, 9.0]]), np.array([1.0, 0.5]))
    assert first.state == STATE_OK
    moved = TRI + np.array([1.0, -2.0, 0.5])
    for pts in (np.zeros((0, 2)), np.array([[100.0, 100.0]])):
        d = law.decide(moved, pts, np.ones(len(pts)))
        assert d.state == STATE_EMPTY and STATE_NAMES[d.state] == "empty"
        assert d.zone_count == 0
        np.testing.assert_array_equal(d.weights, first.weights)
        np.testing.assert_allclose(d.setpoint, first.weights @ moved)
        assert np.isnan(d.centroid).all()


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), extra=st.integers(0, 3), solver=st.sampled_from(["osqp", "closed"]))
def test_the_centroid_is_continuous_in_the_zone(seed: int, extra: int, solver: str) -> None:
    """A target on the edge of counting (its smallest coordinate a hair over epsilon) and a few
    others: moving the zone by a micrometre moves the follower's centroid by no more than a
    few micrometres, whichever way the target goes (a hard in/out rule jumped by metres between
    the target's point and the regenerated centroid)."""
    rng = np.random.default_rng(seed)
    zone = np.array([[0.0, 0.0], [20.0, 0.0], [0.0, 20.0]]) + rng.uniform(-3, 3, (3, 2))
    if geometry.frame_of(zone) is None:
        return
    lam = rng.dirichlet(np.ones(3))
    lam[np.argmin(lam)] = 0.0
    lam = lam / lam.sum() * (1 - 3 * (1e-3 + 1e-9)) + (1e-3 + 1e-9)  # min coordinate eps + 1e-9
    edge_target = lam @ zone
    pts = np.vstack([edge_target, _targets_in(rng, np.column_stack([zone, np.zeros(3)]), extra)[0]])
    inten = rng.uniform(0.2, 1.0, len(pts))
    world = np.vstack([pts, rng.uniform(-40, 40, (20, 2))])
    regen = Regenerator(world, np.concatenate([inten, np.ones(20)]))
    nbr = np.column_stack([zone, np.full(3, 10.0)])
    base = FollowerLaw(2, 1e-3, solver).decide(nbr, pts, inten, regen)
    for _ in range(6):
        moved = nbr.copy()
        moved[:, :2] += rng.normal(0.0, 1e-6, (3, 2))
        d = FollowerLaw(2, 1e-3, solver).decide(moved, pts, inten, regen)
        assert d.state in (STATE_OK, STATE_REGENERATED)
        assert np.linalg.norm(d.centroid - base.centroid) < 1e-4


@pytest.mark.parametrize("solver", ["osqp", "closed"])
def test_empty_zone_with_regenerator(solver: str) -> None:
    world = np.array([[60.0, 5.0], [61.0, 7.0], [-30.0, 40.0]])
    regen = Regenerator(world, np.ones(3), sigma_m=5.0)
    law = FollowerLaw(2, 1e-3, solver)
    d = law.decide(TRI, world, np.ones(3), regen)
    assert d.state == STATE_REGENERATED
    assert d.zone_count == 0
    lam = geometry.barycentric_in(d.centroid, TRI[:, :2])[0]
    assert (lam > 0).all()
    np.testing.assert_allclose(d.centroid, regen.centroids(TRI[None, :, :2])[0])
    assert (d.weights > 1e-3).all()
    np.testing.assert_allclose(d.weights, lam, atol=1e-7)
    assert np.isfinite(d.setpoint).all()


def test_bad_solver() -> None:
    with pytest.raises(ValueError, match="solver"):
        FollowerLaw(2, 1e-3, "cvxpy")


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dim=st.sampled_from([2, 3]), steps=st.integers(1, 8))
def test_osqp_and_closed_solvers_agree(seed: int, dim: int, steps: int) -> None:
    rng = np.random.default_rng(seed)
    a = FollowerLaw(dim, 1e-3, "osqp")
    b = FollowerLaw(dim, 1e-3, "closed")
    zone = rng.normal(size=(dim + 1, 3)) * 20
    world = rng.normal(size=(200, dim)) * 25
    inten = rng.uniform(0.05, 1.0, 200)
    regen = Regenerator(world, inten)
    for _ in range(steps):
        zone = zone + rng.normal(size=zone.shape) * 3  # the neighbours move between decisions
        if _aspect(zone[:, :dim]) < 0.02:
            continue  # slivers: see test_osqp_law_falls_back_to_the_closed_form_in_a_sliver
        da = a.decide(zone, world, inten, regen)
        db = b.decide(zone, world, inten, regen)
        assert da.state == db.state
        np.testing.assert_allclose(da.weights, db.weights, atol=1e-6)
        np.testing.assert_allclose(da.setpoint, db.setpoint, atol=1e-6 * np.abs(zone).max())
    assert a.disagreements == 0


def test_osqp_law_falls_back_to_the_closed_form_in_a_sliver() -> None:
    zone = np.array([[0.0, 0.0, 10.0], [100.0, 0.0, 10.0], [50.0, 0.01, 10.0]])  # 100 m by 1 cm
    pts = np.array([0.2, 0.3, 0.5]) @ zone[:, :2]
    law = FollowerLaw(2, 1e-3, "osqp")
    d = law.decide(zone, pts[None], np.ones(1))
    # OSQP re-solved from the closed form agrees within AGREEMENT, or the closed form stands in
    np.testing.assert_allclose(
        d.weights, closed_form_weights(zone[None, :, :2], pts[None], 1e-3)[0], atol=AGREEMENT
    )
    np.testing.assert_allclose(d.weights, [0.2, 0.3, 0.5], atol=AGREEMENT)


# --- the fleet --------------------------------------------------------------------------------------


def _fleet_law(net: Network, targets: Targets, eps: float = 1e-3) -> FleetLaw:
    pts = targets.positions[:, : net.dim]
    return FleetLaw(net, TargetIndex(pts, targets.intensity), Regenerator(pts, targets.intensity), eps)


def test_the_plan_is_the_fleet_laws_fixed_point(square57: Network, ellipse_targets: Targets) -> None:
    p = plan(square57, ellipse_targets)
    assert p.min_desired_weight > 1e-3
    law = _fleet_law(square57, ellipse_targets)
    setpoints, weights, count, state = law.decide(p.desired_positions, square57.leader_positions)
    assert (state == STATE_OK).all()
    np.testing.assert_array_equal(count, p.zone_counts)
    np.testing.assert_allclose(weights, p.desired_weights, atol=1e-9)
    np.testing.assert_allclose(setpoints, p.desired_positions, atol=1e-8)


def test_fleet_law_matches_follower_laws(square57: Network, ellipse_targets: Targets) -> None:
    rng = np.random.default_rng(2)
    p = plan(square57, ellipse_targets)
    positions = p.desired_positions + rng.normal(size=p.desired_positions.shape) * 3.0
    positions[:5] = square57.leader_positions
    fleet = _fleet_law(square57, ellipse_targets)
    setpoints, weights, count, state = fleet.decide(positions, square57.leader_positions)
    np.testing.assert_array_equal(setpoints[:5], square57.leader_positions)
    regen = fleet.regenerator
    pts = ellipse_targets.positions[:, :2]
    for row, nbrs in enumerate(square57.in_neighbours):
        one = FollowerLaw(2, 1e-3, "closed")
        d = one.decide(positions[nbrs - 1], pts, ellipse_targets.intensity, regen)
        assert d.state == state[row]
        assert d.zone_count == count[row]
        np.testing.assert_allclose(d.weights, weights[row], atol=1e-9)
        np.testing.assert_allclose(d.setpoint, setpoints[square57.first_follower - 1 + row], atol=1e-8)


def test_fleet_law_at_take_off_from_a_stack(square57: Network, ellipse_targets: Targets) -> None:
    law = _fleet_law(square57, ellipse_targets)
    positions = np.zeros((57, 3))
    positions[:, 2] = np.arange(57) * 0.5  # everyone over one point
    positions[:5] = square57.leader_positions
    setpoints, weights, _, state = law.decide(positions, square57.leader_positions)
    assert np.isfinite(setpoints).all()
    np.testing.assert_allclose(weights.sum(1), 1.0)
    # layer 1 sees the leaders: a real zone; deeper zones contain followers stacked at the core
    assert (state[square57.layer_rows(1)] != STATE_DEGENERATE).all()
    assert (state[square57.layer_rows(2)] == STATE_DEGENERATE).any()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_fleet_law_with_a_nan_position(square57: Network, ellipse_targets: Targets) -> None:
    p = plan(square57, ellipse_targets)
    law = _fleet_law(square57, ellipse_targets)
    positions = p.desired_positions.copy()
    positions[5, 0] = np.nan  # agent 6 reports garbage
    _, weights, _, state = law.decide(positions, square57.leader_positions)
    listeners = np.array(law.network.out_neighbours()[6]) - square57.first_follower
    assert (state[listeners] == STATE_DEGENERATE).all()
    assert np.isfinite(weights).all()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_fleet_law_with_an_infinite_position(square57: Network, ellipse_targets: Targets) -> None:
    p = plan(square57, ellipse_targets)
    law = _fleet_law(square57, ellipse_targets)
    positions = p.desired_positions.copy()
    positions[5, 0] = np.inf
    _, weights, _, state = law.decide(positions, square57.leader_positions)
    listeners = np.array(law.network.out_neighbours()[6]) - square57.first_follower
    assert (state[listeners] == STATE_DEGENERATE).all()
    assert np.isfinite(weights).all()


def test_fleet_law_regenerates_empty_zones(square57: Network) -> None:
    targets = builtin("circles", seed=1)
    law = _fleet_law(square57, targets)
    p = plan(square57, targets)
    _, weights, count, state = law.decide(p.desired_positions, square57.leader_positions)
    assert (state == STATE_REGENERATED).any()
    assert (count[state == STATE_REGENERATED] == 0).all()
    assert (weights > 0).all()
    # regenerated zones: the fleet law agrees with the plan's regeneration
    np.testing.assert_allclose(weights, p.desired_weights, atol=1e-9)


# --- the dry run ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_flight(square57: Network, ellipse_targets: Targets) -> Flight:
    grid = layout.reference_grid(square57, 5.0)
    start = np.column_stack([grid, np.full(len(grid), 10.0)])
    return simulate(
        square57,
        ellipse_targets,
        gains_from_poles([-2.5] * 4),
        start,
        duration_s=20.0,
        rate_hz=20.0,
        follower_gains=gains_from_poles([-3.5] * 4),
        shaping=None,  # the paper's loop as written
    )


def test_paper_flight_converges_to_the_plan(
    paper_flight: Flight, square57: Network, ellipse_targets: Targets
) -> None:
    f = paper_flight
    p = plan(square57, ellipse_targets)
    assert f.t_s.shape == (401,)
    assert f.positions.shape == (401, 57, 3)
    assert f.weights.shape == (401, 52, 3)
    err = metrics.max_error(f.positions, p.desired_positions)
    assert err[0] > 10.0  # it starts on a grid, far from the plan
    settled = metrics.settle_time(f.t_s, err, 0.1)
    assert settled is not None and settled <= 12.0
    last = f.weights[-1]
    assert (last > 0).all()
    np.testing.assert_allclose(last.sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose(last, p.desired_weights, atol=1e-3)
    assert (f.zone_state[-1] == STATE_OK).all()
    np.testing.assert_array_equal(f.zone_counts[-1], p.zone_counts)


def test_paper_flight_has_no_nan(paper_flight: Flight) -> None:
    for name in ("t_s", "positions", "setpoints", "weights"):
        arr = getattr(paper_flight, name)
        assert np.isfinite(arr).all(), name
    assert set(np.unique(paper_flight.zone_state)) <= set(STATE_NAMES)
    assert (paper_flight.zone_counts >= 0).all()


def test_paper_flight_leaders_and_start(paper_flight: Flight, square57: Network) -> None:
    f = paper_flight
    np.testing.assert_allclose(f.positions[0, :, 2], 10.0)
    np.testing.assert_allclose(f.positions[-1, :5], square57.leader_positions, atol=1e-3)
    np.testing.assert_array_equal(f.setpoints[:, :5], np.broadcast_to(square57.leader_positions, (401, 5, 3)))
    np.testing.assert_allclose(np.diff(f.t_s), 0.05)
    # nobody collides on the way
    assert metrics.min_separation(f.t_s, f.positions).distance_m > 0.1


def test_simulate_starting_at_the_plan_stays_there(square57: Network, ellipse_targets: Targets) -> None:
    p = plan(square57, ellipse_targets)
    g = gains_from_poles([-2.0] * 4)
    f = simulate(square57, ellipse_targets, g, p.desired_positions, duration_s=2.0, rate_hz=10.0)
    assert f.positions.shape == (21, 57, 3)
    np.testing.assert_allclose(f.positions[-1], p.desired_positions, atol=1e-8)
    np.testing.assert_allclose(f.weights[-1], p.desired_weights, atol=1e-9)
