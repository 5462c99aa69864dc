"""The coverage neural network: the recursive simplex split of the leading polytope.

Numbering follows DESIGN.md section 1 (and so the paper): agents ``1..N_B`` are the boundary
leaders, ``N_B + 1`` is the core, followers are numbered sector by sector and breadth-first
inside a sector. A follower placed in simplex ``(v_0, ..., v_n)`` splits it into ``n + 1``
children, child ``k`` being the simplex with vertex ``k`` replaced by the follower.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from covernet import geometry
from covernet.errors import GeometryError

ROLE_BOUNDARY = "boundary"
ROLE_CORE = "core"
ROLE_FOLLOWER = "follower"


@dataclass(frozen=True)
class Network:
    """The communication graph of a fleet.

    Attributes:
        dim: ``n``, the dimension of the formation (2: a horizontal polygon, 3: a polyhedron).
        n_boundary: ``N_B``, the number of boundary leaders.
        leader_positions: ``(N_B + 1, 3)`` desired positions of the leaders, map frame, metres
            (x east, y north, z up); row ``N_B`` is the core.
        in_neighbours: ``(N_F, n + 1)`` agent ids of each follower's in-neighbours, in the vertex
            order of its simplex; row ``k`` is agent ``N_B + 2 + k``.
        layer: ``(N + 1,)`` layer of each agent id (index 0 unused; leaders are layer 0).
        parent: ``(N + 1,)`` the follower whose split made an agent's simplex (0: none).
        sector: ``(N + 1,)`` 1-based sector (boundary face) of each follower, 0 for leaders.
        faces: ``(N_L, n)`` boundary vertex ids (1-based) of each sector, core excluded.
    """

    dim: int
    n_boundary: int
    leader_positions: np.ndarray
    in_neighbours: np.ndarray
    layer: np.ndarray
    parent: np.ndarray
    sector: np.ndarray
    faces: np.ndarray

    @property
    def n_agents(self) -> int:
        """``N``, all agents."""
        return self.n_boundary + 1 + len(self.in_neighbours)

    @property
    def core_id(self) -> int:
        return self.n_boundary + 1

    @property
    def n_layers(self) -> int:
        return int(self.layer.max())

    @property
    def first_follower(self) -> int:
        return self.n_boundary + 2

    @property
    def follower_ids(self) -> np.ndarray:
        """``(N_F,)`` follower agent ids in numbering order."""
        return np.arange(self.first_follower, self.n_agents + 1)

    @property
    def leader_ids(self) -> np.ndarray:
        return np.arange(1, self.n_boundary + 2)

    def role(self, agent_id: int) -> str:
        """``"boundary"``, ``"core"`` or ``"follower"``."""
        if not 1 <= agent_id <= self.n_agents:
            raise KeyError(f"agent {agent_id} is not in this network (1..{self.n_agents})")
        if agent_id <= self.n_boundary:
            return ROLE_BOUNDARY
        if agent_id == self.core_id:
            return ROLE_CORE
        return ROLE_FOLLOWER

    def neighbours_of(self, agent_id: int) -> tuple[int, ...]:
        """In-neighbour ids of an agent in simplex order; empty for leaders."""
        if self.role(agent_id) != ROLE_FOLLOWER:
            return ()
        return tuple(int(j) for j in self.in_neighbours[agent_id - self.first_follower])

    def layer_rows(self, layer: int) -> np.ndarray:
        """Follower rows (0-based into ``in_neighbours``) of one layer, in id order."""
        return np.flatnonzero(self.layer[self.first_follower :] == layer)

    @functools.cached_property
    def children(self) -> np.ndarray:
        """``(N_F, n+1)`` follower row of each follower's child ``k`` (its simplex with vertex
        ``k`` replaced by the follower), -1 in the last layer."""
        out = np.full((len(self.in_neighbours), self.dim + 1), -1, dtype=np.int64)
        first = self.first_follower
        parent = self.parent[first:]
        rows = np.flatnonzero(parent)
        slot = np.argmax(self.in_neighbours[rows] == parent[rows, None], axis=1)
        out[parent[rows] - first, slot] = rows
        return out

    def out_neighbours(self) -> dict[int, list[int]]:
        """For each agent id, the followers that listen to it."""
        out: dict[int, list[int]] = {i: [] for i in range(1, self.n_agents + 1)}
        for row, nbrs in enumerate(self.in_neighbours):
            for j in nbrs:
                out[int(j)].append(self.first_follower + row)
        return out


def _split(sectors: list[tuple[int, ...]], n_boundary: int, layers: int) -> tuple:
    """Number the followers of every sector breadth-first; returns the network's tables."""
    in_neighbours: list[tuple[int, ...]] = []
    layer_of: list[int] = []
    parent_of: list[int] = []
    sector_of: list[int] = []
    next_id = n_boundary + 2
    for s, simplex in enumerate(sectors, start=1):
        frontier: list[tuple[tuple[int, ...], int]] = [(simplex, 0)]
        for depth in range(1, layers + 1):
            children: list[tuple[tuple[int, ...], int]] = []
            for verts, parent in frontier:
                me = next_id
                next_id += 1
                in_neighbours.append(verts)
                layer_of.append(depth)
                parent_of.append(parent)
                sector_of.append(s)
                for k in range(len(verts)):
                    children.append(((*verts[:k], me, *verts[k + 1 :]), me))
            frontier = children
    return in_neighbours, layer_of, parent_of, sector_of


def build_network(
    boundary: np.ndarray,
    core: np.ndarray,
    layers: int,
    altitude_m: float = 0.0,
    faces: np.ndarray | None = None,
) -> Network:
    """Build the coverage network of a leading polygon (n = 2) or polyhedron (n = 3).

    Args:
        boundary: ``(N_B, n)`` boundary leaders' desired positions, map frame, metres. For n = 2
            they are horizontal ``[x, y]`` and counter-clockwise; for n = 3 ``[x, y, z]``.
        core: ``(n,)`` the core leader's desired position, strictly inside.
        layers: number of follower layers ``M`` (>= 1).
        altitude_m: for n = 2, the leaders' altitude (their z); ignored for n = 3.
        faces: for n = 3, ``(F, 3)`` 0-based outward triangles of the boundary; computed from the
            convex hull when None.

    Returns:
        The :class:`Network`; for n = 2 sector ``k`` is ``(core, h_k, h_k+1)``, for n = 3 sector
        ``k`` is ``(core, a, b, c)`` of boundary face ``k``.

    Raises:
        GeometryError: on a polytope that violates Assumptions 1 and 2, or layers < 1.
    """
    b = np.asarray(boundary, dtype=float)
    c = np.asarray(core, dtype=float)
    if isinstance(layers, bool) or not isinstance(layers, (int, np.integer)) or layers < 1:
        raise GeometryError(f"layers must be a whole number >= 1 (got {layers!r})", part="layers")
    if b.ndim != 2 or b.shape[1] not in (2, 3):
        raise GeometryError("boundary vertices must all be [x, y] (n = 2) or [x, y, z] (n = 3)")
    dim = b.shape[1]
    nb = len(b)
    if dim == 2:
        geometry.check_polygon(b, c)
        face_idx = np.array([[k, (k + 1) % nb] for k in range(nb)])
        leaders = np.zeros((nb + 1, 3))
        leaders[:nb, :2] = b
        leaders[nb, :2] = c
        leaders[:, 2] = float(altitude_m)
    else:
        face_idx = geometry.hull_faces(b) if faces is None else np.asarray(faces, dtype=int)
        geometry.check_polyhedron(b, c, face_idx)
        leaders = np.vstack([b, c[None]])
    core_id = nb + 1
    sectors = [(core_id, *tuple(int(v) + 1 for v in f)) for f in face_idx]
    nbrs, layer_of, parent_of, sector_of = _split(sectors, nb, int(layers))
    n_total = nb + 1 + len(nbrs)
    layer = np.zeros(n_total + 1, dtype=np.int64)
    parent = np.zeros(n_total + 1, dtype=np.int64)
    sector = np.zeros(n_total + 1, dtype=np.int64)
    layer[nb + 2 :] = layer_of
    parent[nb + 2 :] = parent_of
    sector[nb + 2 :] = sector_of
    return Network(
        dim=dim,
        n_boundary=nb,
        leader_positions=leaders,
        in_neighbours=np.array(nbrs, dtype=np.int64).reshape(-1, dim + 1),
        layer=layer,
        parent=parent,
        sector=sector,
        faces=face_idx + 1,
    )


def follower_count(n_sectors: int, dim: int, layers: int) -> int:
    """Followers of a network: ``N_L * sum_{l<M} (n+1)^l``."""
    return n_sectors * sum((dim + 1) ** level for level in range(layers))
