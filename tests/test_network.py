"""The network's numbering (DESIGN.md section 1, the paper's checks) and its input validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SQUARE, regular_polygon
from scipy.spatial import ConvexHull

from covernet import geometry
from covernet.errors import GeometryError
from covernet.network import (
    ROLE_BOUNDARY,
    ROLE_CORE,
    ROLE_FOLLOWER,
    Network,
    build_network,
    follower_count,
)

CUBE = np.array([[x, y, z] for x in (-10.0, 10.0) for y in (-10.0, 10.0) for z in (0.0, 20.0)])
OCTAHEDRON = np.array(
    [[10.0, 0, 10], [-10.0, 0, 10], [0, 10.0, 10], [0, -10.0, 10], [0, 0, 20.0], [0, 0, 0.0]]
)


# --- the paper's checks --------------------------------------------------------------------------


def test_pentagon_two_layers_has_26_agents_and_paper_layer_one(pentagon26: Network) -> None:
    net = pentagon26
    assert net.n_agents == 26
    assert net.n_boundary == 5
    assert net.core_id == 6
    assert net.first_follower == 7
    layer1 = set((net.layer_rows(1) + net.first_follower).tolist())
    assert layer1 == {7, 11, 15, 19, 23}
    assert len(net.layer_rows(2)) == 15


def test_pentagon_layer_one_zones_are_the_sectors(pentagon26: Network) -> None:
    net = pentagon26
    for k, agent in enumerate((7, 11, 15, 19, 23)):
        h_k = k + 1
        h_next = (k + 1) % 5 + 1
        assert net.neighbours_of(agent) == (6, h_k, h_next)
        assert net.sector[agent] == k + 1


def test_square_three_layers_is_the_paper_fleet(square57: Network) -> None:
    net = square57
    assert net.n_agents == 57
    assert net.n_layers == 3
    assert [len(net.layer_rows(layer)) for layer in (1, 2, 3)] == [4, 12, 36]
    assert set(net.neighbours_of(41)) == {5, 32, 34}
    assert len(net.in_neighbours) == follower_count(4, 2, 3) == 52


def test_square_breadth_first_inside_a_sector(square57: Network) -> None:
    net = square57
    # sector 1 = (core 5, h1, h2) holds agents 6..18: 6 is layer 1, 7..9 layer 2, 10..18 layer 3
    assert net.neighbours_of(6) == (5, 1, 2)
    assert [net.neighbours_of(a) for a in (7, 8, 9)] == [(6, 1, 2), (5, 6, 2), (5, 1, 6)]
    assert net.neighbours_of(10) == (7, 1, 2)  # first child of 7
    assert net.neighbours_of(18) == (5, 1, 9)  # last child of 9
    assert net.sector[6:19].tolist() == [1] * 13
    assert net.neighbours_of(19) == (5, 2, 3)  # sector 2 starts
    assert net.neighbours_of(45) == (5, 4, 1)  # the last sector wraps to h_1


def test_leader_positions_and_altitude(square57: Network) -> None:
    pos = square57.leader_positions
    assert pos.shape == (5, 3)
    np.testing.assert_array_equal(pos[:4, :2], SQUARE)
    np.testing.assert_array_equal(pos[4], [0.0, 0.0, 10.0])
    assert (pos[:, 2] == 10.0).all()


def test_roles(square57: Network) -> None:
    net = square57
    assert [net.role(i) for i in (1, 4, 5, 6, 57)] == [
        ROLE_BOUNDARY,
        ROLE_BOUNDARY,
        ROLE_CORE,
        ROLE_FOLLOWER,
        ROLE_FOLLOWER,
    ]
    assert net.neighbours_of(3) == ()
    assert net.neighbours_of(5) == ()
    for bad in (0, 58, -1):
        with pytest.raises(KeyError):
            net.role(bad)
    np.testing.assert_array_equal(net.leader_ids, [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(net.follower_ids, np.arange(6, 58))


# --- structure, for any network --------------------------------------------------------------------


def _networks() -> list[tuple[str, Network]]:
    return [
        ("triangle-1", build_network(regular_polygon(3), [1.0, -2.0], 1)),
        ("pentagon-2", build_network(regular_polygon(5), [0.0, 0.0], 2)),
        ("square-3", build_network(SQUARE, [0.0, 0.0], 3)),
        ("hexagon-3", build_network(regular_polygon(6, 30.0), [3.0, 4.0], 3)),
        ("cube-2", build_network(CUBE, [1.0, -2.0, 9.0], 2)),
        ("octahedron-3", build_network(OCTAHEDRON, [0.5, 0.5, 10.5], 3)),
    ]


NETWORKS = _networks()


@pytest.mark.parametrize("name,net", NETWORKS, ids=[n for n, _ in NETWORKS])
def test_counts_per_layer(name: str, net: Network) -> None:
    n_sectors = len(net.faces)
    k = net.dim + 1
    for layer in range(1, net.n_layers + 1):
        assert len(net.layer_rows(layer)) == n_sectors * k ** (layer - 1)
    assert len(net.in_neighbours) == follower_count(n_sectors, net.dim, net.n_layers)
    assert net.n_agents == net.n_boundary + 1 + len(net.in_neighbours)
    assert net.in_neighbours.shape == (len(net.in_neighbours), k)


@pytest.mark.parametrize("name,net", NETWORKS, ids=[n for n, _ in NETWORKS])
def test_sector_parent_and_layer_consistency(name: str, net: Network) -> None:
    first = net.first_follower
    leaders = set(range(1, net.core_id + 1))
    assert (net.layer[1:first] == 0).all()
    assert (net.sector[1:first] == 0).all()
    assert (net.parent[1:first] == 0).all()
    for row, nbrs in enumerate(net.in_neighbours):
        me = first + row
        nbrs = [int(j) for j in nbrs]
        assert len(set(nbrs)) == net.dim + 1, "in-neighbours must be distinct"
        assert all(j < me for j in nbrs), "in-neighbours are numbered before the follower"
        par = int(net.parent[me])
        if net.layer[me] == 1:
            assert par == 0
            face = [int(v) for v in net.faces[net.sector[me] - 1]]
            assert nbrs == [net.core_id, *face]
        else:
            assert par in nbrs
            assert net.layer[par] == net.layer[me] - 1
            assert net.sector[par] == net.sector[me]
            # the zone is the parent's zone with one vertex replaced by the parent
            parent_nbrs = [int(j) for j in net.neighbours_of(par)]
            slot = nbrs.index(par)
            expected = parent_nbrs.copy()
            expected[slot] = par
            assert nbrs == expected
        # every in-neighbour is a leader, or in the same sector
        for j in nbrs:
            assert j in leaders or net.sector[j] == net.sector[me]
    # sectors are contiguous runs, in order
    sec = net.sector[first:]
    assert (np.diff(sec) >= 0).all()
    assert sec[0] == 1 and sec[-1] == len(net.faces)


@pytest.mark.parametrize("name,net", NETWORKS, ids=[n for n, _ in NETWORKS])
def test_children_consistent_with_parent(name: str, net: Network) -> None:
    first = net.first_follower
    kids = net.children
    assert kids.shape == (len(net.in_neighbours), net.dim + 1)
    last = net.layer[first:] == net.n_layers
    assert (kids[last] == -1).all()
    assert (kids[~last] >= 0).all()
    seen = set()
    for row in range(len(net.in_neighbours)):
        for slot, child in enumerate(kids[row]):
            if child < 0:
                continue
            child = int(child)
            seen.add(child)
            assert net.parent[first + child] == first + row
            expected = net.in_neighbours[row].copy()
            expected[slot] = first + row
            np.testing.assert_array_equal(net.in_neighbours[child], expected)
    # every follower beyond layer 1 is exactly one follower's child
    assert seen == set(np.flatnonzero(net.layer[first:] > 1).tolist())


@pytest.mark.parametrize("name,net", NETWORKS, ids=[n for n, _ in NETWORKS])
def test_out_neighbours_invert_in_neighbours(name: str, net: Network) -> None:
    out = net.out_neighbours()
    assert set(out) == set(range(1, net.n_agents + 1))
    pairs = {(j, i) for i, listeners in out.items() for j in listeners}
    expected = {(int(i), int(j)) for i in net.follower_ids for j in net.neighbours_of(int(i))}
    assert pairs == expected


def test_follower_count_formula() -> None:
    assert follower_count(4, 2, 3) == 52
    assert follower_count(5, 2, 2) == 20
    assert follower_count(12, 3, 2) == 60
    assert follower_count(8, 3, 1) == 8


# --- n = 3 -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "vertices,core,n_faces",
    [(CUBE, [1.0, -2.0, 9.0], 12), (OCTAHEDRON, [0.5, 0.5, 10.5], 8)],
    ids=["cube", "octahedron"],
)
def test_polyhedron_gives_tetrahedral_zones(vertices: np.ndarray, core: list, n_faces: int) -> None:
    net = build_network(vertices, core, 2)
    assert net.dim == 3
    assert net.faces.shape == (n_faces, 3)
    assert net.in_neighbours.shape == (follower_count(n_faces, 3, 2), 4)
    assert len(net.in_neighbours) == n_faces * (1 + 4)
    np.testing.assert_array_equal(net.leader_positions, np.vstack([vertices, core]))
    # the layer-1 tetrahedra (core + one face each) tile the polyhedron: no gap, no overlap
    pos = net.leader_positions
    volumes = [geometry.simplex_volume(pos[net.in_neighbours[r] - 1]) for r in net.layer_rows(1)]
    assert min(volumes) > 0
    assert sum(volumes) == pytest.approx(ConvexHull(vertices).volume, rel=1e-12)
    # faces are outward: the core is on the inner side of every one
    for a, b, c in net.faces - 1:
        normal = np.cross(pos[b] - pos[a], pos[c] - pos[a])
        assert np.dot(normal, np.asarray(core) - pos[a]) < 0
    # each layer-2 zone is a layer-1 tetrahedron with one vertex replaced by its follower
    for row in net.layer_rows(2):
        me = net.first_follower + row
        par = int(net.parent[me])
        assert len(set(net.neighbours_of(me)) & set(net.neighbours_of(par))) == 3


def test_polyhedron_with_given_faces() -> None:
    tetra = np.array([[0.0, 0, 0], [10.0, 0, 0], [0, 10.0, 0], [0, 0, 10.0]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    net = build_network(tetra, [2.0, 2.0, 2.0], 1, faces=faces)
    np.testing.assert_array_equal(net.faces, faces + 1)
    assert [net.neighbours_of(i) for i in range(6, 10)] == [
        (5, 1, 3, 2),
        (5, 1, 2, 4),
        (5, 1, 4, 3),
        (5, 2, 3, 4),
    ]


# --- bad input ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "boundary,core,match",
    [
        # a dart: vertex 3 is reflex
        ([[0, 0], [10, 0], [5, 2], [10, 10], [0, 10]], [2, 5], "convex"),
        (SQUARE[::-1], [0, 0], "clockwise"),
        ([[0, 0], [5, 0], [10, 0], [10, 10], [0, 10]], [5, 5], "collinear"),
        ([[0, 0], [10, 0], [10, 0], [10, 10], [0, 10]], [5, 5], "collinear"),  # repeated vertex
        ([[0, 0], [1, 0], [2, 0]], [1, 0], "."),  # all collinear
        (SQUARE, [60, 0], "inside"),  # core outside
        (SQUARE, [50, 0], "inside"),  # core on an edge
        (SQUARE, [50, 50], "inside"),  # core on a vertex
        (SQUARE, [0, -50], "inside"),
        (SQUARE, [0, -50 + 1e-12], "inside"),  # not strictly inside
        # a pentagram: every turn is left, but the edges cross
        (regular_polygon(5)[[0, 2, 4, 1, 3]], [0, 0], "simple"),
        ([[0, 0], [1, 0]], [0.5, 0.1], "3 vertices"),
        ([[0, 0], [10, 0], [0, 10]], [1, 1, 1], "core"),
        ([[0, 0], [10, 0], [0, float("nan")]], [1, 1], "finite"),
        ([[0, 0], [10, 0], [0, 10]], [1, float("inf")], "finite"),
    ],
    ids=[
        "non-convex",
        "clockwise",
        "collinear",
        "repeated-vertex",
        "all-collinear",
        "core-outside",
        "core-on-edge",
        "core-on-vertex",
        "core-on-bottom-edge",
        "core-1e-12-inside",
        "pentagram",
        "two-vertices",
        "core-3d",
        "nan-vertex",
        "inf-core",
    ],
)
def test_bad_polygon_raises(boundary: list, core: list, match: str) -> None:
    with pytest.raises(GeometryError, match=match):
        build_network(np.asarray(boundary, dtype=float), np.asarray(core, dtype=float), 2)


@pytest.mark.parametrize("layers", [0, -1, 2.0, 1.5, "2", True, None])
def test_bad_layers_raise(layers: object) -> None:
    with pytest.raises(GeometryError, match="layers"):
        build_network(SQUARE, [0.0, 0.0], layers)  # type: ignore[arg-type]


def test_numpy_integer_layers_accepted() -> None:
    net = build_network(SQUARE, [0.0, 0.0], np.int64(2))
    assert net.n_agents == 5 + 4 + 12


def test_polygon_check_is_strict_about_a_barely_inside_core() -> None:
    # 1 mm inside a 100 m square is still strictly inside
    net = build_network(SQUARE, [0.0, -50.0 + 1e-3], 1)
    assert net.n_agents == 9


@pytest.mark.parametrize(
    "vertices,core,match",
    [
        (CUBE, [0.0, 0.0, 25.0], "inside"),  # above the cube
        (CUBE, [0.0, 0.0, 20.0], "inside"),  # on the top face
        (CUBE, [10.0, 10.0, 20.0], "inside"),  # on a vertex
        (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]), [0.5, 0.5, 0.0], "flat"),
        (np.vstack([CUBE, [[0.0, 0.0, 10.0]]]), [1.0, 1.0, 9.0], "hull"),  # a vertex inside
        (CUBE[:3], [0.0, 0.0, 10.0], "4 vertices"),
    ],
    ids=["core-outside", "core-on-face", "core-on-vertex", "coplanar", "vertex-inside", "three-vertices"],
)
def test_bad_polyhedron_raises(vertices: np.ndarray, core: list, match: str) -> None:
    with pytest.raises(GeometryError, match=match):
        build_network(vertices, np.asarray(core, dtype=float), 2)


def test_inward_faces_rejected() -> None:
    tetra = np.array([[0.0, 0, 0], [10.0, 0, 0], [0, 10.0, 0], [0, 0, 10.0]])
    inward = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    with pytest.raises(GeometryError, match="inside"):
        build_network(tetra, [2.0, 2.0, 2.0], 1, faces=inward)


def test_bad_boundary_shape_raises() -> None:
    with pytest.raises(GeometryError):
        build_network(np.zeros((4, 4)), np.zeros(4), 1)
    with pytest.raises(GeometryError):
        build_network(np.zeros(4), np.zeros(1), 1)


def test_rotated_polygon_numbering_independent_of_coordinates() -> None:
    # the numbering depends only on the vertex order, not the geometry
    a = build_network(SQUARE, [0.0, 0.0], 3)
    rot = math.radians(37.0)
    r = np.array([[math.cos(rot), -math.sin(rot)], [math.sin(rot), math.cos(rot)]])
    b = build_network(SQUARE @ r.T * 2.0 + [100.0, -40.0], [100.0 + 3.0, -40.0 - 5.0], 3)
    np.testing.assert_array_equal(a.in_neighbours, b.in_neighbours)
    np.testing.assert_array_equal(a.parent, b.parent)
    np.testing.assert_array_equal(a.sector, b.sector)
