"""The followers' weight QP: OSQP against the closed form, and the closed form against the KKT
conditions of the QP (an independent optimality check)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covernet import geometry
from covernet.weights import WeightQP, closed_form_weights, normalize

pytestmark = pytest.mark.filterwarnings("ignore:The default value of raise_error:PendingDeprecationWarning")

PROPERTY = settings(max_examples=100, deadline=None)

_QP = {(dim, eps): WeightQP(dim, eps) for dim in (2, 3) for eps in (0.0, 1e-3, 0.05)}


def random_zone(rng: np.random.Generator, dim: int, sliver: float | None = None) -> np.ndarray:
    """A well-shaped simplex ``(n+1, n)``; with ``sliver`` its last vertex sits that fraction of
    the zone's size off the face of the others."""
    scale = 10.0 ** rng.uniform(-1, 3)
    while True:
        v = rng.normal(size=(dim + 1, dim)) * scale + rng.normal(size=dim) * 5 * scale
        if sliver is not None:
            face = rng.dirichlet(np.ones(dim)) @ v[:dim]
            normal = rng.normal(size=dim)
            if dim == 2:
                edge = v[1] - v[0]
                normal = np.array([-edge[1], edge[0]])
            else:
                normal = np.cross(v[1] - v[0], v[2] - v[0])
            normal /= np.linalg.norm(normal)
            v[dim] = face + sliver * np.ptp(v[:dim], axis=0).max() * normal
        if geometry.degenerate(v[None])[0]:
            continue
        if sliver is not None or aspect(v) > 0.05:
            return v


def aspect(simplex: np.ndarray) -> float:
    """Volume over (longest edge)^n / n!: about 1 for a fat simplex, 0 for a flat one."""
    n = simplex.shape[1]
    longest = max(np.linalg.norm(a - b) for a in simplex for b in simplex)
    return geometry.simplex_volume(simplex) * math.factorial(n) / longest**n


def random_centroid(rng: np.random.Generator, zone: np.ndarray, where: str) -> np.ndarray:
    k = len(zone)
    if where == "inside":
        lam = rng.dirichlet(np.ones(k))
    elif where == "near-edge":
        lam = rng.dirichlet(np.ones(k))
        lam[rng.integers(k)] = rng.uniform(-1e-3, 2e-3)
        lam /= lam.sum()
    else:  # outside: some coordinates negative, active constraints
        lam = rng.normal(size=k) * 2
        lam[0] = 1 - lam[1:].sum()
    return lam @ zone


def kkt_residual(zone: np.ndarray, centroid: np.ndarray, w: np.ndarray, eps: float) -> float:
    """Largest violation of the QP's KKT conditions, in the centred and scaled coordinates."""
    a, b = normalize(zone, centroid)
    grad = 2 * a @ (w @ a - b)  # d/dw of ||w A - b||^2
    free = w > eps + 1e-7
    # stationarity: grad_j + lam = mu_j, mu_j >= 0, mu_j = 0 on free weights
    lam = -grad[free].mean() if free.any() else -grad.min()
    viol = 0.0
    if free.any():
        viol = max(viol, float(np.abs(grad[free] + lam).max()))
    if (~free).any():
        viol = max(viol, float(max(0.0, -(grad[~free] + lam).min())))
    return viol


@PROPERTY
@given(
    seed=st.integers(0, 2**32 - 1),
    dim=st.sampled_from([2, 3]),
    eps=st.sampled_from([0.0, 1e-3, 0.05]),
    where=st.sampled_from(["inside", "near-edge", "outside"]),
)
def test_osqp_agrees_with_closed_form(seed: int, dim: int, eps: float, where: str) -> None:
    rng = np.random.default_rng(seed)
    zone = random_zone(rng, dim)
    centroid = random_centroid(rng, zone, where)
    closed = closed_form_weights(zone[None], centroid[None], eps)[0]
    w, solved = _QP[dim, eps].solve(zone, centroid)
    assert solved
    np.testing.assert_allclose(w, closed, atol=1e-6, rtol=0)
    for weights in (w, closed):
        assert weights.sum() == pytest.approx(1.0, abs=1e-12)
        assert (weights >= eps - 1e-15).all()
    assert kkt_residual(zone, centroid, closed, eps) < 1e-7
    lam = geometry.barycentric_in(centroid, zone)[0]
    if (lam >= eps).all():
        # the unconstrained optimum is feasible: the weights are the barycentric coordinates
        np.testing.assert_allclose(closed, lam, atol=1e-9)
        np.testing.assert_allclose(closed @ zone, centroid, atol=1e-6 * np.abs(zone).max())


@PROPERTY
@given(
    seed=st.integers(0, 2**32 - 1),
    dim=st.sampled_from([2, 3]),
    thin=st.floats(1e-2, 1e-1),
    where=st.sampled_from(["inside", "near-edge", "outside"]),
)
def test_thin_zones_osqp_agrees(seed: int, dim: int, thin: float, where: str) -> None:
    rng = np.random.default_rng(seed)
    zone = random_zone(rng, dim, sliver=thin)
    centroid = random_centroid(rng, zone, where)
    eps = 1e-3
    closed = closed_form_weights(zone[None], centroid[None], eps)[0]
    w, _ = _QP[dim, eps].solve(zone, centroid)  # when OSQP gives up the closed form stands in
    np.testing.assert_allclose(w, closed, atol=1e-6, rtol=0)


@PROPERTY
@given(
    seed=st.integers(0, 2**32 - 1),
    dim=st.sampled_from([2, 3]),
    thin=st.floats(1e-6, 1e-2),
    where=st.sampled_from(["inside", "near-edge", "outside"]),
)
def test_sliver_zones_closed_form_is_optimal(seed: int, dim: int, thin: float, where: str) -> None:
    rng = np.random.default_rng(seed)
    zone = random_zone(rng, dim, sliver=thin)
    centroid = random_centroid(rng, zone, where)
    eps = 1e-3
    closed = closed_form_weights(zone[None], centroid[None], eps)[0]
    assert np.isfinite(closed).all()
    assert (closed >= eps - 1e-15).all() and closed.sum() == pytest.approx(1.0)
    assert kkt_residual(zone, centroid, closed, eps) < 1e-6
    lam = geometry.barycentric_in(centroid, zone)[0]
    if (lam >= eps).all():
        np.testing.assert_allclose(closed, lam, atol=1e-6)


def test_osqp_agrees_with_closed_form_in_a_sliver() -> None:
    zone = np.array([[0.0, 0.0], [100.0, 0.0], [50.0, 0.01]])  # 100 m by 1 cm
    centroid = np.array([0.2, 0.3, 0.5]) @ zone
    closed = closed_form_weights(zone[None], centroid[None], 1e-3)[0]
    np.testing.assert_allclose(closed, [0.2, 0.3, 0.5], atol=1e-9)
    w, solved = WeightQP(2, 1e-3).solve(zone, centroid)
    assert not solved or np.abs(w - closed).max() < 1e-6


def test_closed_form_batch_matches_one_by_one() -> None:
    rng = np.random.default_rng(4)
    zones = np.array([random_zone(rng, 2) for _ in range(50)])
    wheres = ["inside", "outside", "near-edge"]
    cents = np.array([random_centroid(rng, z, wheres[i % 3]) for i, z in enumerate(zones)])
    batch = closed_form_weights(zones, cents, 1e-3)
    for z in range(50):
        np.testing.assert_allclose(batch[z], closed_form_weights(zones[z : z + 1], cents[z : z + 1], 1e-3)[0])
    # a frames argument gives the same answer
    frames = geometry.simplex_frames(zones)
    np.testing.assert_array_equal(closed_form_weights(zones, cents, 1e-3, frames), batch)


def test_closed_form_hand_examples() -> None:
    tri = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    # inside: barycentric coordinates
    np.testing.assert_allclose(closed_form_weights(tri, np.array([[0.2, 0.3]]), 0.0)[0], [0.5, 0.2, 0.3])
    # beyond vertex 1 along the x axis: the projection is vertex 1 (w = (0, 1, 0) at eps = 0)
    np.testing.assert_allclose(
        closed_form_weights(tri, np.array([[3.0, 0.0]]), 0.0)[0], [0, 1, 0], atol=1e-12
    )
    # below the edge (0,0)-(1,0): the projection is straight up onto it
    np.testing.assert_allclose(
        closed_form_weights(tri, np.array([[0.4, -2.0]]), 0.0)[0], [0.6, 0.4, 0], atol=1e-12
    )
    # with eps the projection is onto the shrunk simplex
    w = closed_form_weights(tri, np.array([[3.0, 0.0]]), 0.1)[0]
    np.testing.assert_allclose(w, [0.1, 0.8, 0.1], atol=1e-12)


def test_degenerate_zone_gets_equal_weights() -> None:
    flat = np.array([[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]])
    np.testing.assert_allclose(closed_form_weights(flat, np.array([[1.0, 0.0]]), 1e-3)[0], [1 / 3] * 3)


def test_epsilon_moves_the_equilibrium() -> None:
    # DESIGN pitfall (3): a desired weight below eps cannot be reached
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    centroid = np.array([0.5, 0.0005])  # barycentric (0.4995, 0.5, 0.0005)
    w, solved = WeightQP(2, 1e-3).solve(tri, centroid)
    assert solved
    assert w[2] == pytest.approx(1e-3, abs=1e-9)
    assert not np.allclose(w @ tri, centroid, atol=1e-5)


def test_warm_started_solver_is_reusable() -> None:
    rng = np.random.default_rng(9)
    qp = WeightQP(2, 1e-3)
    for _ in range(200):
        zone = random_zone(rng, 2)
        c = random_centroid(rng, zone, "outside")
        w, solved = qp.solve(zone, c)
        assert solved
        np.testing.assert_allclose(w, closed_form_weights(zone[None], c[None], 1e-3)[0], atol=1e-6)
    assert qp.replaced == 0


@pytest.mark.parametrize("eps", [-1e-3, 1 / 3, 0.5])
def test_bad_epsilon(eps: float) -> None:
    with pytest.raises(ValueError, match="epsilon"):
        WeightQP(2, eps)


def test_normalize_is_affine() -> None:
    zone = np.array([[100.0, 200.0], [104.0, 200.0], [100.0, 203.0]])
    a, b = normalize(zone, np.array([101.0, 201.0]))
    np.testing.assert_allclose(a.mean(0), 0.0, atol=1e-12)
    assert np.sqrt((a**2).sum(1)).max() == pytest.approx(1.0)
    lam = geometry.barycentric_in([101.0, 201.0], zone)
    np.testing.assert_allclose(geometry.barycentric_in(b, a), lam, atol=1e-12)
