"""Simplices, barycentric coordinates, the degeneracy test, and the zone index built on them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covernet import geometry, zones
from covernet.errors import GeometryError
from covernet.zones import TargetIndex


def _random_simplices(rng: np.random.Generator, count: int, dim: int, scale: float = 10.0) -> np.ndarray:
    out = []
    while len(out) < count:
        s = rng.normal(size=(dim + 1, dim)) * scale + rng.normal(size=dim) * 3 * scale
        if geometry.simplex_volume(s) > 1e-3 * scale**dim:
            out.append(s)
    return np.array(out)


@pytest.mark.parametrize("dim", [2, 3])
def test_barycentric_reproduces_points(dim: int) -> None:
    rng = np.random.default_rng(dim)
    simp = _random_simplices(rng, 200, dim)
    pts = rng.normal(size=(200, dim)) * 20
    origin, inverse, ok = geometry.simplex_frames(simp)
    assert ok.all()
    lam = geometry.barycentric(pts, origin, inverse)
    np.testing.assert_allclose(lam.sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("zk,zkn->zn", lam, simp), pts, atol=1e-9)
    # against a plain linear solve
    for z in range(0, 200, 17):
        m = np.vstack([simp[z].T, np.ones(dim + 1)])
        np.testing.assert_allclose(lam[z], np.linalg.solve(m, np.append(pts[z], 1.0)), atol=1e-9)


@pytest.mark.parametrize("dim", [2, 3])
def test_barycentric_with_owner_matches_per_point(dim: int) -> None:
    rng = np.random.default_rng(10 + dim)
    simp = _random_simplices(rng, 7, dim)
    origin, inverse, _ = geometry.simplex_frames(simp)
    pts = rng.normal(size=(50, dim)) * 10
    owner = rng.integers(0, 7, size=50)
    got = geometry.barycentric(pts, origin, inverse, owner)
    want = geometry.barycentric(pts, origin[owner], inverse[owner])
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_vertices_have_unit_coordinates() -> None:
    tri = np.array([[1.0, 2.0], [7.0, -1.0], [3.0, 9.0]])
    np.testing.assert_allclose(geometry.barycentric_in(tri, tri), np.eye(3), atol=1e-12)
    tet = np.array([[0.0, 0, 0], [2.0, 0, 0], [0, 3.0, 0], [0, 0, 4.0]])
    np.testing.assert_allclose(geometry.barycentric_in(tet, tet), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(geometry.barycentric_in(tet.mean(0), tet), [[0.25] * 4], atol=1e-12)


def test_inside_is_closed() -> None:
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    pts = np.array([[0.2, 0.2], [0.5, 0.0], [0.0, 0.0], [0.5, 0.5], [-1e-6, 0.5], [0.6, 0.6], [2.0, 2.0]])
    got = geometry.inside(geometry.barycentric_in(pts, tri))
    assert got.tolist() == [True, True, True, True, False, False, False]


@pytest.mark.parametrize(
    "simplex",
    [
        [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]],  # collinear
        [[3.0, 3.0], [3.0, 3.0], [3.0, 3.0]],  # coincident
        [[0.0, 0.0], [0.0, 0.0], [5.0, 1.0]],  # two coincide
        [[0.0, 0.0], [1e-7, 0.0], [0.0, 1e-7]],  # sub-micrometre
        [[0.0, 0.0], [100.0, 0.0], [50.0, 1e-9]],  # flatter than DEGENERATE_RATIO
    ],
    ids=["collinear", "coincident", "two-coincide", "tiny", "sliver"],
)
def test_degenerate_triangles(simplex: list) -> None:
    s = np.asarray(simplex, dtype=float)[None]
    assert geometry.degenerate(s).tolist() == [True]
    _, inverse, ok = geometry.simplex_frames(s)
    assert ok.tolist() == [False]
    assert np.isfinite(inverse).all() and (inverse == 0).all()
    with pytest.raises(GeometryError, match="degenerate"):
        geometry.barycentric_in(np.zeros((1, 2)), s[0])


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_nan_triangle_is_degenerate() -> None:
    s = np.array([[[0.0, 0.0], [1.0, float("nan")], [0.0, 1.0]]])
    assert geometry.degenerate(s).tolist() == [True]
    assert geometry.simplex_frames(s)[2].tolist() == [False]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_infinite_triangle_is_degenerate() -> None:
    s = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, float("inf")]]])
    assert geometry.degenerate(s).tolist() == [True]
    assert geometry.simplex_frames(s)[2].tolist() == [False]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_nan_triangle_frame_inverse_is_zero() -> None:
    s = np.array([[[0.0, 0.0], [1.0, float("nan")], [0.0, 1.0]]])
    _, inverse, ok = geometry.simplex_frames(s)
    assert not ok[0]
    assert (inverse == 0).all()


def test_thin_but_valid_triangle_is_not_degenerate() -> None:
    # a 1e-6 aspect ratio sliver is still a triangle (the threshold is 1e-9)
    s = np.array([[[0.0, 0.0], [100.0, 0.0], [50.0, 1e-4]]])
    assert geometry.degenerate(s).tolist() == [False]
    lam = geometry.barycentric_in([[50.0, 5e-5]], s[0])
    np.testing.assert_allclose(lam[0], [0.25, 0.25, 0.5], atol=1e-9)


def test_degenerate_tetrahedra() -> None:
    flat = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 0]])
    good = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    assert geometry.degenerate(np.array([flat, good])).tolist() == [True, False]
    _, _, ok = geometry.simplex_frames(np.array([flat, good]))
    assert ok.tolist() == [False, True]


def test_simplex_volume() -> None:
    assert geometry.simplex_volume([[0, 0], [4, 0], [0, 3]]) == pytest.approx(6.0)
    assert geometry.simplex_volume([[0, 0], [0, 3], [4, 0]]) == pytest.approx(6.0)  # orientation-free
    assert geometry.simplex_volume([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]) == pytest.approx(1 / 6)


def test_hull_faces_of_a_cube_are_outward() -> None:
    cube = np.array([[x, y, z] for x in (0.0, 2.0) for y in (0.0, 2.0) for z in (0.0, 2.0)])
    faces = geometry.hull_faces(cube)
    assert faces.shape == (12, 3)
    total = 0.0
    for a, b, c in faces:
        normal = np.cross(cube[b] - cube[a], cube[c] - cube[a])
        assert np.dot(normal, cube[a] - cube.mean(0)) > 0
        total += np.dot(normal, cube[a]) / 6.0  # divergence theorem
    assert total == pytest.approx(8.0)


# --- the zone index ------------------------------------------------------------------------------------


def _brute(points: np.ndarray, simplices: np.ndarray, tol: float = geometry.INSIDE_TOL) -> set:
    hits = set()
    for z, s in enumerate(simplices):
        if geometry.degenerate(s[None])[0]:
            continue
        m = np.vstack([s.T, np.ones(len(s))])
        lam = np.linalg.solve(m, np.vstack([points.T, np.ones(len(points))])).T
        for h in np.flatnonzero((lam >= -tol).all(1)):
            hits.add((z, int(h)))
    return hits


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dim=st.sampled_from([2, 3]), n_zones=st.integers(1, 60))
def test_target_index_query_matches_brute_force(seed: int, dim: int, n_zones: int) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(rng.integers(1, 400), dim)) * 20
    inten = rng.uniform(0.05, 1.0, len(pts))
    simp = _random_simplices(rng, n_zones, dim, scale=rng.uniform(2, 30))
    if n_zones > 3:
        simp[0] = simp[1][[0, 0, *range(2, dim + 1)]]  # a degenerate zone gets no hit
    index = TargetIndex(pts, inten)
    hits = index.query(simp)
    got = set(zip(hits.owner.tolist(), hits.index.tolist(), strict=True))
    assert got == _brute(pts, simp)
    # the coordinates reported are those of the target in its zone
    for o, h, c in zip(hits.owner, hits.index, hits.coords, strict=True):
        np.testing.assert_allclose(c @ simp[o], pts[h], atol=1e-8)
        assert c.sum() == pytest.approx(1.0)
    # centroids: dense path, grid path (through zone_mass) and the brute force agree
    cen, count, mass, share = index.centroids(simp)
    cen_g, count_g, mass_g, share_g = index.zone_mass(hits, len(simp))
    np.testing.assert_array_equal(share, count)
    np.testing.assert_array_equal(share_g, count)
    np.testing.assert_array_equal(count, count_g)
    np.testing.assert_allclose(mass, mass_g, rtol=1e-12)
    for z in range(len(simp)):
        members = [h for (o, h) in got if o == z]
        assert count[z] == len(members)
        if members:
            t = inten[members]
            np.testing.assert_allclose(cen[z], t @ pts[members] / t.sum(), atol=1e-9)
            np.testing.assert_allclose(cen_g[z], cen[z], atol=1e-9)
        else:
            assert np.isnan(cen[z]).all() and np.isnan(cen_g[z]).all()


def test_centroids_grid_path_matches_dense(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-50, 50, size=(3000, 2))
    inten = rng.uniform(0.1, 1.0, 3000)
    simp = _random_simplices(rng, 120, 2, scale=15)
    index = TargetIndex(pts, inten)
    monkeypatch.setattr(zones, "DENSE_LIMIT", 10**9)  # force every target against every zone
    dense = index.centroids(simp)
    monkeypatch.setattr(zones, "DENSE_LIMIT", 0)  # force the grid
    grid = index.centroids(simp)
    for a, b in zip(dense, grid, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9)
    # with the weights' bound, each target with its share: the two paths still agree
    monkeypatch.setattr(zones, "DENSE_LIMIT", 10**9)
    dense_e = index.centroids(simp, epsilon=1e-3)
    monkeypatch.setattr(zones, "DENSE_LIMIT", 0)
    grid_e = index.centroids(simp, epsilon=1e-3)
    for a, b in zip(dense_e, grid_e, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9)
    assert ((dense_e[3] > 0) & (dense_e[3] < dense_e[1])).any()  # some targets count in part
    frames = geometry.simplex_frames(simp)
    for z in np.flatnonzero(frames[2])[:20]:
        lam = geometry.barycentric_in(pts, simp[z])
        s = geometry.membership(lam, 1e-3)
        assert dense_e[3][z] == pytest.approx(s.sum())
        if s.sum() > 0:
            np.testing.assert_allclose(dense_e[0][z], (s * inten) @ pts / (s * inten).sum(), atol=1e-9)
    counts = index.centroids(simp, normalization="count")
    has = dense[1] > 0
    np.testing.assert_allclose(counts[0][has], dense[0][has] * (dense[2][has] / dense[1][has])[:, None])


def test_targets_on_shared_edge_count_in_both_zones() -> None:
    # two triangles sharing the edge x = 0; targets exactly on it belong to both (closed sets)
    simp = np.array([[[0.0, -1.0], [0.0, 1.0], [-1.0, 0.0]], [[0.0, -1.0], [1.0, 0.0], [0.0, 1.0]]])
    pts = np.array([[0.0, 0.0], [0.0, 0.5], [-0.5, 0.1], [0.5, -0.1]])
    hits = TargetIndex(pts, np.ones(4)).query(simp)
    got = set(zip(hits.owner.tolist(), hits.index.tolist(), strict=True))
    assert got == {(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 3)}


def test_regular_hexagon_barycentre() -> None:
    # the centroid of six unit masses at a hexagon's vertices, seen from a big enclosing triangle
    hexagon = np.array([[math.cos(a), math.sin(a)] for a in np.linspace(0, 2 * math.pi, 7)[:-1]])
    tri = np.array([[[-5.0, -5.0], [5.0, -5.0], [0.0, 5.0]]])
    cen, count, mass, _ = TargetIndex(hexagon + np.array([0.3, -0.2]), np.ones(6)).centroids(tri)
    assert count.tolist() == [6]
    assert mass.tolist() == [6.0]
    np.testing.assert_allclose(cen[0], [0.3, -0.2], atol=1e-12)


def test_grid_of_a_flat_3d_target_set_stays_small() -> None:
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-50, 50, (2000, 2)), np.zeros(2000)])
    index = TargetIndex(pts, np.ones(2000))
    index._build_grid()
    # about H / per_cell cells are wanted; allow a generous factor
    assert int(np.prod(index.dims)) <= 100 * len(pts)


def test_grid_query_with_targets_on_one_line() -> None:
    # all targets at one y: the grid is flat along y; zones above, below and across the line
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(-10, 10, 400), np.full(400, 5.0)])
    index = TargetIndex(pts, np.ones(400))
    zones = rng.uniform(-12, 12, (40, 3, 2))
    zones[:10, :, 1] += 20.0  # wholly above the line
    hits = index.query(zones)
    got = set(zip(hits.owner.tolist(), hits.index.tolist(), strict=True))
    want = {
        (z, h)
        for z in range(len(zones))
        if not geometry.degenerate(zones[z : z + 1])[0]
        for h in np.flatnonzero(geometry.inside(geometry.barycentric_in(pts, zones[z]))).tolist()
    }
    assert got == want and len(want) > 0


def test_one_zone_in_a_large_world_from_the_strip_matches_every_target_tested(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # the sensor's question: one zone among 20,000 targets, some on the zones' vertices and edges
    rng = np.random.default_rng(5)
    pts = rng.uniform(-200, 200, size=(20_000, 2))
    zones_ = _random_simplices(rng, 60, 2, scale=20)
    pts[:60] = zones_[:, 0]  # a target on a vertex of each zone
    pts[60:120] = 0.5 * (zones_[:, 1] + zones_[:, 2])  # and one on an edge
    index = TargetIndex(pts, np.ones(len(pts)))
    strips = [index.query(z[None]) for z in zones_]
    monkeypatch.setattr(zones, "STRIP_MIN_TARGETS", 10**9)  # every target against the zone
    dense = [index.query(z[None]) for z in zones_]
    assert sum(len(h.index) for h in strips) > 120
    for a, b in zip(strips, dense, strict=True):
        np.testing.assert_array_equal(a.index, b.index)
        np.testing.assert_array_equal(a.owner, b.owner)
        np.testing.assert_allclose(a.coords, b.coords, atol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_widen_simplex_moves_every_face_by_the_margin(dim: int) -> None:
    rng = np.random.default_rng(7)
    margin_m = 2.0
    for simplex in _random_simplices(rng, 200, dim):
        wide = geometry.widen_simplex(simplex, margin_m)
        _, inverse = geometry.frame_of(simplex)
        grads = np.vstack([-inverse.sum(axis=0), inverse])
        g = np.linalg.norm(grads, axis=1)
        inradius = 1.0 / g.sum()
        spokes = np.linalg.norm(simplex - (g[:, None] * simplex).sum(0) / g.sum(), axis=1)
        # each vertex's barycentric coordinate in the widened simplex, over a face's height
        # there, is the distance kept beyond the original faces: margin_m unless capped
        expected = min(margin_m, 3.0 * margin_m * inradius / spokes.max())
        coords = geometry.barycentric_in(simplex, wide)
        _, inv_wide = geometry.frame_of(wide)
        g_wide = np.linalg.norm(np.vstack([-inv_wide.sum(axis=0), inv_wide]), axis=1)
        gap_m = (coords / g_wide).min(axis=0)  # each original face's distance to its widened one
        assert np.allclose(gap_m, expected, rtol=1e-6)
        assert (coords >= -1e-12).all()  # the widened simplex contains the original


def test_widen_simplex_caps_a_slivers_sharp_vertices() -> None:
    sliver = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 1.0]])
    wide = geometry.widen_simplex(sliver, 5.0)
    assert np.linalg.norm(wide - sliver, axis=1).max() == pytest.approx(15.0)
    assert (geometry.barycentric_in(sliver, wide) >= -1e-12).all()
    assert np.array_equal(geometry.widen_simplex(sliver, 0.0), sliver)
