"""Algorithm 1: the hierarchical planner against a plain one and an independent reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SQUARE, regular_polygon
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from covernet import geometry
from covernet.errors import GeometryError
from covernet.network import Network, build_network
from covernet.planning import (
    ZONE_DEGENERATE,
    ZONE_OK,
    ZONE_REGENERATED,
    Plan,
    plan,
    plan_direct,
)
from covernet.regeneration import Regenerator
from covernet.targets import Targets, builtin
from covernet.weights import WeightQP, closed_form_weights
from covernet.zones import TargetIndex

pytestmark = pytest.mark.filterwarnings("ignore:The default value of raise_error:PendingDeprecationWarning")

PROPERTY = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])

OCTAHEDRON = np.array(
    [[10.0, 0, 10], [-10.0, 0, 10], [0, 10.0, 10], [0, -10.0, 10], [0, 0, 20.0], [0, 0, 0.0]]
)


# --- random instances ------------------------------------------------------------------------------


def random_polygon(rng: np.random.Generator, sides: int) -> tuple[np.ndarray, np.ndarray]:
    """A strictly convex counter-clockwise polygon and a core strictly inside it."""
    while True:
        gaps = rng.uniform(0.3, 1.0, sides)
        ang = rng.uniform(0, 2 * math.pi) + np.cumsum(gaps) / gaps.sum() * 2 * math.pi
        radius = rng.uniform(20.0, 80.0) * rng.uniform(0.8, 1.2, sides)
        pts = np.column_stack([radius * np.cos(ang), radius * np.sin(ang)]) * [1.0, rng.uniform(0.5, 1.0)]
        pts += rng.uniform(-100, 100, 2)
        hull = ConvexHull(pts)
        boundary = pts[hull.vertices]  # counter-clockwise for 2-D hulls
        if len(boundary) < 3:
            continue
        weights = 0.8 * rng.dirichlet(np.ones(len(boundary))) + 0.2 / len(boundary)
        core = weights @ boundary
        try:
            geometry.check_polygon(boundary, core)
        except GeometryError:
            continue
        return boundary, core


def uniform_in_polygon(rng: np.random.Generator, boundary: np.ndarray, count: int) -> np.ndarray:
    lo, hi = boundary.min(0), boundary.max(0)
    eq = ConvexHull(boundary).equations
    out = np.zeros((0, 2))
    while len(out) < count:
        cand = rng.uniform(lo, hi, size=(2 * count, 2))
        cand = cand[(cand @ eq[:, :2].T + eq[:, 2] < 0).all(1)]
        out = np.vstack([out, cand])
    return out[:count]


def random_targets(
    rng: np.random.Generator, boundary: np.ndarray, count: int, low_intensity: float, clusters: int
) -> Targets:
    """Uniform targets in the polygon, plus Gaussian clusters; intensities in [low, 1]."""
    xy = uniform_in_polygon(rng, boundary, count)
    scale = float(np.ptp(boundary, axis=0).max())
    parts = [xy]
    for _ in range(clusters):
        centre = xy[rng.integers(len(xy))]
        parts.append(centre + rng.normal(size=(count // 4, 2)) * scale * rng.uniform(0.02, 0.2))
    xy = np.vstack(parts)
    inten = rng.uniform(low_intensity, 1.0, len(xy))
    z = rng.uniform(-5, 5, len(xy))  # ignored by the n = 2 zone test
    return Targets(np.column_stack([xy, z]), inten)


def check_barycentric(p: Plan) -> None:
    """Desired weights are the desired positions' barycentric coordinates in their zones."""
    dim = p.network.dim
    zones = p.desired_zones()
    first = p.network.first_follower
    np.testing.assert_allclose(p.desired_weights.sum(1), 1.0, atol=1e-12)
    rebuilt = np.einsum("fk,fkc->fc", p.desired_weights, zones)
    np.testing.assert_allclose(rebuilt, p.desired_positions[first - 1 :], atol=1e-8)
    for row in range(0, len(zones), 7):
        lam = geometry.barycentric_in(p.desired_positions[first - 1 + row, :dim], zones[row, :, :dim])
        np.testing.assert_allclose(lam[0], p.desired_weights[row], atol=1e-9)


def assert_same_plan(a: Plan, b: Plan, atol: float = 1e-9) -> None:
    np.testing.assert_allclose(a.desired_positions, b.desired_positions, atol=atol, rtol=0)
    np.testing.assert_allclose(a.desired_weights, b.desired_weights, atol=atol, rtol=0)
    np.testing.assert_array_equal(a.zone_counts, b.zone_counts)


# --- hierarchical = direct -----------------------------------------------------------------------


NETS = {
    "pentagon-2": build_network(regular_polygon(5), [0.0, 0.0], 2),
    "square-3": build_network(SQUARE, [0.0, 0.0], 3, altitude_m=10.0),
    "offset-hexagon-3": build_network(regular_polygon(6, 40.0), [6.0, -4.0], 3),
}


@PROPERTY
@given(
    name=st.sampled_from(sorted(NETS)),
    seed=st.integers(0, 2**32 - 1),
    count=st.integers(300, 1500),
    clusters=st.integers(0, 3),
    low=st.floats(0.05, 1.0),
    normalization=st.sampled_from(["weighted", "count"]),
    on_edges=st.booleans(),
)
@pytest.mark.slow
def test_plan_equals_plan_direct(
    name: str, seed: int, count: int, clusters: int, low: float, normalization: str, on_edges: bool
) -> None:
    net = NETS[name]
    rng = np.random.default_rng(seed)
    boundary = net.leader_positions[: net.n_boundary, :2]
    if normalization == "count":
        low = max(low, 0.85)  # keeps most deep zones non-empty
    targets = random_targets(rng, boundary, count, low, clusters)
    if on_edges:
        # targets exactly on the sector edges and on the leaders: both neighbours own them
        core = net.leader_positions[-1, :2]
        t = rng.uniform(0, 1, (len(boundary), 3))
        edge_pts = core + t[:, :, None] * (boundary[:, None, :] - core)
        extra = np.vstack([edge_pts.reshape(-1, 2), boundary, core])
        targets = Targets(
            np.vstack([targets.positions, np.column_stack([extra, np.zeros(len(extra))])]),
            np.concatenate([targets.intensity, np.ones(len(extra))]),
        )
    hier = plan(net, targets, normalization)
    assume((hier.zone_state == ZONE_OK).all())
    try:
        direct = plan_direct(net, targets, normalization)
    except (ValueError, GeometryError):
        assume(False)
        raise
    event(f"{normalization}, {'min weight < 0' if hier.min_desired_weight < 0 else 'inside'}")
    assert hier.normalization == normalization
    assert_same_plan(hier, direct)
    check_barycentric(hier)
    if net.leader_positions[0, 2] == 10.0:
        np.testing.assert_allclose(hier.desired_positions[:, 2], 10.0, atol=1e-9)


@pytest.mark.parametrize("shape", ["ellipse", "triangle"])
def test_paper_fleet_plan_equals_direct(square57: Network, shape: str) -> None:
    targets = builtin(shape, seed=1)
    hier = plan(square57, targets)
    assert (hier.zone_state == ZONE_OK).all()
    assert_same_plan(hier, plan_direct(square57, targets))
    np.testing.assert_array_equal(hier.desired_positions[:5], square57.leader_positions)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plan_equals_direct_in_3d(seed: int) -> None:
    net = build_network(OCTAHEDRON, [0.5, 0.5, 10.5], 2)
    rng = np.random.default_rng(seed)
    # uniform in the octahedron |x| + |y| + |z - 10| <= 10
    pts = rng.uniform(-10, 10, (20000, 3))
    pts = pts[np.abs(pts).sum(1) <= 10][:3000] + np.array([0.0, 0.0, 10.0])
    targets = Targets(pts, rng.uniform(0.2, 1.0, len(pts)))
    hier = plan(net, targets, "weighted")
    assert (hier.zone_state == ZONE_OK).all()
    assert hier.desired_weights.shape == (40, 4)
    assert_same_plan(hier, plan_direct(net, targets, "weighted"))
    check_barycentric(hier)
    assert hier.min_desired_weight >= 1e-3
    # the count form's points are projected onto the weights' bounds (what the QP flies), so a
    # child zone can be a sliver that counts no target and is regenerated
    counted = plan(net, targets, "count")
    assert counted.min_desired_weight >= 1e-3 - 1e-12
    check_barycentric(counted)


def test_prebuilt_index_gives_the_same_plan(square57: Network, ellipse_targets: Targets) -> None:
    index = TargetIndex(ellipse_targets.positions[:, :2], ellipse_targets.intensity)
    assert_same_plan(plan(square57, ellipse_targets, index=index), plan(square57, ellipse_targets), 0.0)


def test_plan_accessors(square57: Network, ellipse_targets: Targets) -> None:
    p = plan(square57, ellipse_targets)
    assert p.desired_positions.shape == (57, 3)
    assert p.desired_weights.shape == (52, 3)
    np.testing.assert_array_equal(p.position(41), p.desired_positions[40])
    w = p.weights_of(41)
    assert set(w) == {5, 32, 34}
    assert sum(w.values()) == pytest.approx(1.0)
    rebuilt = sum(wj * p.position(j) for j, wj in w.items())
    np.testing.assert_allclose(rebuilt, p.position(41), atol=1e-9)
    assert p.min_desired_weight == pytest.approx(p.desired_weights.min())
    assert p.desired_zones().shape == (52, 3, 3)
    # zone counts: the first layer's zones share out the targets, those within epsilon of a
    # sector edge counting for neither zone (on the boundary, in both)
    layer1 = square57.layer_rows(1)
    assert p.zone_counts[layer1].sum() <= len(ellipse_targets)
    assert p.zone_counts[layer1].sum() + p.boundary_counts[layer1].sum() >= len(ellipse_targets)
    assert p.regeneration_reason(0) == ""


def test_unknown_normalization(square57: Network, ellipse_targets: Targets) -> None:
    with pytest.raises(ValueError, match="normalization"):
        plan(square57, ellipse_targets, "median")


# --- weighted: inside, positive -----------------------------------------------------------------------


@PROPERTY
@given(
    seed=st.integers(0, 2**32 - 1),
    sides=st.integers(3, 8),
    layers=st.integers(1, 3),
    count=st.integers(200, 1500),
    clusters=st.integers(0, 2),
    low=st.floats(0.01, 1.0),
)
def test_weighted_centroids_inside_their_zones(
    seed: int, sides: int, layers: int, count: int, clusters: int, low: float
) -> None:
    rng = np.random.default_rng(seed)
    boundary, core = random_polygon(rng, sides)
    net = build_network(boundary, core, layers)
    targets = random_targets(rng, boundary, count, low, clusters)
    p = plan(net, targets)
    check_barycentric(p)
    ok = p.zone_state == ZONE_OK
    # every zone that was not regenerated holds targets, and no zone is degenerate when every
    # zone holds at least two targets
    assert (p.zone_counts[ok] > 0).all()
    assert (p.zone_counts[p.zone_state == ZONE_REGENERATED] == 0).all()
    # inside, closed, for every state
    assert (p.desired_weights >= -geometry.INSIDE_TOL).all()
    event("all zones hold >= 2 targets" if p.zone_counts.min() >= 2 else "a zone holds < 2 targets")
    if p.zone_counts.min() >= 2:
        assert ok.all()
        assert (p.desired_weights > 0).all()
        assert p.min_desired_weight > 0
    # the followers' QP at eps = 0 recovers the desired weights from the desired zone and position
    zones = p.desired_zones()[:, :, :2]
    cents = p.desired_positions[net.first_follower - 1 :, :2]
    closed = closed_form_weights(zones[ok], cents[ok], 0.0)
    np.testing.assert_allclose(closed, np.maximum(p.desired_weights[ok], 0.0), atol=1e-9)
    rows = [r for r in np.flatnonzero(ok)[:12] if _aspect(zones[r]) > 0.05]
    for r in rows:
        w, solved = _QP.solve(zones[r], cents[r])
        assert solved
        np.testing.assert_allclose(w, p.desired_weights[r], atol=1e-6)


_QP = WeightQP(2, 0.0)


def _aspect(tri: np.ndarray) -> float:
    longest = max(np.linalg.norm(a - b) for a in tri for b in tri)
    return 2.0 * geometry.simplex_volume(tri) / longest**2


# --- empty zones ---------------------------------------------------------------------------------------


def test_empty_zone_is_regenerated_strictly_inside(square57: Network) -> None:
    rng = np.random.default_rng(5)
    # every target in sector 1 (the south triangle): sectors 2..4 are empty
    xy = rng.uniform([-30, -48], [30, -5], (400, 2))
    xy = xy[np.abs(xy[:, 0]) < -xy[:, 1] - 1]
    targets = Targets(np.column_stack([xy, np.zeros(len(xy))]), rng.uniform(0.1, 1, len(xy)))
    p = plan(square57, targets)
    sector = square57.sector[square57.first_follower :]
    assert (p.zone_state[sector == 1] == ZONE_OK).all()
    assert (p.zone_state[sector != 1] == ZONE_REGENERATED).all()
    assert (p.zone_counts[sector != 1] == 0).all()
    zones = p.desired_zones()[:, :, :2]
    first = square57.first_follower
    for row in np.flatnonzero(sector != 1):
        lam = geometry.barycentric_in(p.desired_positions[first - 1 + row, :2], zones[row])[0]
        assert (lam > 1e-6).all()
        np.testing.assert_allclose(lam, p.desired_weights[row], atol=1e-9)
    assert np.isfinite(p.desired_positions).all()
    with pytest.raises(ValueError, match="empty zone"):
        plan_direct(square57, targets)


def test_disjoint_circles_regenerate(square57: Network) -> None:
    targets = builtin("circles", seed=1)
    p = plan(square57, targets)
    regen = p.zone_state == ZONE_REGENERATED
    assert regen.any()
    assert not (p.zone_state == ZONE_DEGENERATE).any()
    assert (p.desired_weights[regen] > 0).all()
    assert (p.desired_weights > 0).all()


def test_single_target(square57: Network) -> None:
    targets = Targets([[10.0, -30.0, 0.0]], [0.5])
    p = plan(square57, targets)
    assert np.isfinite(p.desired_positions).all()
    assert np.isfinite(p.desired_weights).all()
    np.testing.assert_allclose(p.desired_weights.sum(1), 1.0)
    np.testing.assert_allclose(p.position(6)[:2], [10.0, -30.0])  # layer 1 of sector 1 sits on it


# --- the paper's count normalization ------------------------------------------------------------------


def test_count_normalization_is_projected_onto_the_weights_bounds() -> None:
    net = build_network([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]], [50.0, 50.0], 1)
    rng = np.random.default_rng(0)
    xy = np.array([80.0, 50.0]) + rng.normal(size=(10, 2))
    targets = Targets(np.column_stack([xy, np.zeros(10)]), np.full(10, 0.1))
    counted = plan(net, targets, "count")
    weighted = plan(net, targets, "weighted")
    east = 1  # row 1 is sector 2, (core, (100, 0), (100, 100))
    # sum T d / |D| = 0.1 * mean(d) lies out of the zone; the follower flies the QP's answer, the
    # nearest point whose weights are all >= epsilon, and so does the plan
    raw = 0.1 * xy.mean(0)
    zone = counted.desired_zones()[east, :, :2]
    expected = closed_form_weights(zone[None], raw[None], 1e-3)[0]
    np.testing.assert_allclose(counted.desired_weights[east], expected, atol=1e-12)
    assert counted.desired_weights[east].min() == pytest.approx(1e-3)
    assert (weighted.desired_weights[east] > 1e-3).all()
    np.testing.assert_allclose(weighted.desired_positions[5 + east, :2], xy.mean(0), atol=1e-9)


def test_count_normalization_on_the_paper_fleet_keeps_every_weight_at_epsilon(
    square57: Network, ellipse_targets: Targets
) -> None:
    counted = plan(square57, ellipse_targets, "count")
    # the raw formula gives weights as low as -16.7 here (DESIGN.md); projected, none is below eps
    assert counted.min_desired_weight == pytest.approx(1e-3)
    check_barycentric(counted)
    assert plan(square57, ellipse_targets).min_desired_weight > 1e-3


# --- an independent reference implementation of Algorithm 1 (n = 2) -------------------------------


class EmptyZoneError(Exception):
    pass


def _area(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Signed area of triangles (a, b, c), broadcast over leading axes."""
    return 0.5 * (
        (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
    )


EPSILON = 1e-3
RAMP = 0.1


def reference_plan(
    boundary: np.ndarray, core: np.ndarray, layers: int, xy: np.ndarray, t: np.ndarray, regen=None
):
    """Algorithm 1 from DESIGN.md, with its own numbering: returns in-neighbours, positions, weights.
    A target counts for a zone where its barycentric coordinates all exceed EPSILON, its mass
    ramping in over the next RAMP of them; a zone short of one target's worth (which takes the
    rest from its regeneration, ``regen(zone (3, 2)) -> (2,)``) raises EmptyZoneError without one."""
    nb = len(boundary)
    pos = {i + 1: np.asarray(boundary[i], float) for i in range(nb)}
    pos[nb + 1] = np.asarray(core, float)
    in_nbrs: list[tuple[int, int, int]] = []
    weights: list[np.ndarray] = []
    next_id = nb + 2
    for k in range(1, nb + 1):
        level = [(nb + 1, k, k % nb + 1)]
        for _ in range(layers):
            children = []
            for a, b, c in level:
                pa, pb, pc = pos[a], pos[b], pos[c]
                whole = _area(pa, pb, pc)
                lam = np.stack([_area(xy, pb, pc), _area(pa, xy, pc), _area(pa, pb, xy)], 1) / whole
                share = np.clip((lam.min(1) - EPSILON) / RAMP, 0.0, 1.0)
                worth, mass = share.sum(), (t * share).sum()
                if worth < 1.0 and regen is None:
                    raise EmptyZoneError
                p = ((t * share)[:, None] * xy).sum(0)
                if worth < 1.0:
                    p = p + (1.0 - worth) * regen(np.array([pa, pb, pc]))
                    mass = mass + 1.0 - worth
                p = p / mass
                w = np.linalg.solve(
                    np.array([[pa[0], pb[0], pc[0]], [pa[1], pb[1], pc[1]], [1, 1, 1]]), [*p, 1]
                )
                me = next_id
                next_id += 1
                pos[me] = p
                in_nbrs.append((a, b, c))
                weights.append(w)
                children += [(me, b, c), (a, me, c), (a, b, me)]
            level = children
    positions = np.array([pos[i] for i in range(1, next_id)])
    return np.array(in_nbrs), positions, np.array(weights)


@PROPERTY
@given(
    seed=st.integers(0, 2**32 - 1),
    sides=st.integers(3, 9),
    layers=st.integers(1, 3),
    count=st.integers(300, 2000),
    low=st.floats(0.01, 1.0),
    clusters=st.integers(0, 1),
)
def test_plan_matches_independent_reference(
    seed: int, sides: int, layers: int, count: int, low: float, clusters: int
) -> None:
    rng = np.random.default_rng(seed)
    boundary, core = random_polygon(rng, sides)
    targets = random_targets(rng, boundary, count, low, clusters)
    try:
        nbrs, positions, weights = reference_plan(
            boundary, core, layers, targets.positions[:, :2], targets.intensity
        )
    except EmptyZoneError:
        assume(False)
        raise
    altitude = float(rng.uniform(0, 50))
    net = build_network(boundary, core, layers, altitude_m=altitude)
    p = plan(net, targets)
    assert (p.zone_state == ZONE_OK).all()
    np.testing.assert_array_equal(net.in_neighbours, nbrs)
    np.testing.assert_allclose(p.desired_positions[:, :2], positions, atol=1e-6, rtol=0)
    np.testing.assert_allclose(p.desired_positions[:, 2], altitude, atol=1e-6)
    np.testing.assert_allclose(p.desired_weights, weights, atol=1e-6, rtol=0)
    # for the weighted centroid every desired position is inside its zone
    assert (weights > 0).all() or p.zone_counts.min() < 2
    assert (p.desired_weights >= -1e-9).all()


def test_reference_on_the_paper_fleet(square57: Network, ellipse_targets: Targets) -> None:
    xy = ellipse_targets.positions[:, :2]
    regenerator = Regenerator(xy, ellipse_targets.intensity)
    nbrs, positions, weights = reference_plan(
        SQUARE,
        np.zeros(2),
        3,
        xy,
        ellipse_targets.intensity,
        lambda zone: regenerator.centroids(zone[None])[0],
    )
    p = plan(square57, ellipse_targets)
    assert len(p.partly_regenerated()) == 2  # two zones blend in their regeneration
    np.testing.assert_array_equal(square57.in_neighbours, nbrs)
    np.testing.assert_allclose(p.desired_positions[:, :2], positions, atol=1e-6, rtol=0)
    np.testing.assert_allclose(p.desired_weights, weights, atol=1e-6, rtol=0)
