"""Simplices, barycentric coordinates and polytope checks, batched with numpy.

Every function works for any dimension ``n`` (2 or 3 here): a simplex has ``n + 1``
vertices in ``R^n``. Arrays follow the shapes given in each docstring.
"""

from __future__ import annotations

import math

import numpy as np

from covernet.errors import GeometryError

#: The largest coordinate of a map, metres: a point farther than 1,000 km from the map's origin
#: is an error (in a fleet file, a target file or a payload), not a place to fly to.
MAX_COORD_M = 1.0e6

#: Barycentric coordinates down to ``-INSIDE_TOL`` count as inside: simplices are closed sets
#: (the paper's convex hulls), and a point on a shared face belongs to both neighbours.
INSIDE_TOL = 1e-9

#: A simplex whose volume is below this fraction of (longest edge)^n / n! is degenerate.
DEGENERATE_RATIO = 1e-9


def simplex_frames(simplices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Affine frames of a batch of simplices.

    Args:
        simplices: ``(Z, n+1, n)`` vertex coordinates.

    Returns:
        ``origin`` ``(Z, n)`` (vertex 0), ``inverse`` ``(Z, n, n)`` mapping ``x - origin`` to the
        barycentric coordinates of vertices ``1..n``, and ``ok`` ``(Z,)``: False where the simplex
        is degenerate (its inverse is then zero).
    """
    simplices = np.asarray(simplices, dtype=float)
    origin = simplices[:, 0, :]
    edges = simplices[:, 1:, :] - origin[:, None, :]  # (Z, n, n): row k is vertex k+1 - vertex 0
    ok = ~degenerate(simplices, edges)
    if simplices.shape[-1] == 2:
        # closed-form 2x2 inverse of the frame whose columns are the edges
        (a, c), (b, d) = edges[:, 0, :].T, edges[:, 1, :].T
        det = a * d - b * c
        inv_det = np.divide(1.0, det, out=np.zeros_like(det), where=ok)
        inverse = np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], 1) * inv_det[:, None, None]
        inverse[~ok] = 0.0
        return origin, inverse, ok
    frame = np.swapaxes(edges, 1, 2)  # columns are edges
    inverse = np.zeros_like(frame)
    if ok.any():
        inverse[ok] = np.linalg.inv(frame[ok])
    return origin, inverse, ok


def degenerate(simplices: np.ndarray, edges: np.ndarray | None = None) -> np.ndarray:
    """Which simplices are too flat to define barycentric coordinates.

    Args:
        simplices: ``(Z, n+1, n)`` vertex coordinates in metres.
        edges: ``simplices[:, 1:] - simplices[:, :1]`` if already computed.

    Returns:
        ``(Z,)`` bool, True where volume < DEGENERATE_RATIO * (longest edge)^n / n!, or where the
        longest edge is under a micrometre, or where a coordinate is not finite.
    """
    simplices = np.asarray(simplices, dtype=float)
    z, k, n = simplices.shape
    if edges is None:
        edges = simplices[:, 1:, :] - simplices[:, :1, :]
    if n == 2:
        det = np.abs(edges[:, 0, 0] * edges[:, 1, 1] - edges[:, 0, 1] * edges[:, 1, 0])
    else:
        det = np.abs(np.linalg.det(edges)) if z else np.zeros(0)
    longest2 = np.zeros(z)
    for i in range(k):
        for j in range(i + 1, k):
            d = simplices[:, i, :] - simplices[:, j, :]
            longest2 = np.maximum(longest2, np.einsum("zn,zn->z", d, d))
    longest = np.sqrt(longest2)
    finite = np.isfinite(simplices).all(axis=(1, 2))
    with np.errstate(invalid="ignore"):
        bad = ~(det >= DEGENERATE_RATIO * longest**n) | ~(longest >= 1e-6) | ~finite
    return bad


def barycentric(
    points: np.ndarray, origin: np.ndarray, inverse: np.ndarray, owner: np.ndarray | None = None
) -> np.ndarray:
    """Barycentric coordinates of points in simplices.

    Args:
        points: ``(P, n)``.
        origin, inverse: from :func:`simplex_frames`, ``(Z, n)`` and ``(Z, n, n)``.
        owner: ``(P,)`` index of the simplex each point is expressed in; None means ``P == Z``
            and point ``k`` goes with simplex ``k``.

    Returns:
        ``(P, n+1)`` coordinates, summing to 1, ordered as the simplex's vertices.
    """
    points = np.asarray(points, dtype=float)
    n = points.shape[1]
    if owner is None:
        rel = points - origin
        tail = np.einsum("pij,pj->pi", inverse, rel)
    else:
        # gather scalars, not (P, n, n) blocks: P can be millions
        rel = [points[:, j] - origin[owner, j] for j in range(n)]
        tail = np.empty((len(points), n))
        for i in range(n):
            acc = inverse[owner, i, 0] * rel[0]
            for j in range(1, n):
                acc += inverse[owner, i, j] * rel[j]
            tail[:, i] = acc
    head = 1.0 - tail.sum(axis=1, keepdims=True)
    return np.concatenate([head, tail], axis=1)


def frame_of(simplex: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The affine frame of one simplex, cheaply (the batched :func:`simplex_frames` costs tens of
    microseconds of numpy overhead for a single zone).

    Args:
        simplex: ``(n+1, n)`` vertices.

    Returns:
        ``(origin (n,), inverse (n, n))``, or None when the simplex is degenerate by the rule of
        :func:`degenerate`.
    """
    simplex = np.asarray(simplex, dtype=float)
    if not np.isfinite(simplex).all():
        return None
    n = simplex.shape[1]
    edges = simplex[1:] - simplex[0]
    det = abs(float(np.linalg.det(edges)))
    diff = simplex[:, None, :] - simplex[None, :, :]
    longest = math.sqrt(float((diff * diff).sum(-1).max()))
    if not (longest >= 1e-6 and det >= DEGENERATE_RATIO * longest**n):
        return None
    return simplex[0], np.linalg.inv(edges.T)


def widen_simplex(simplex: np.ndarray, margin_m: float, reach: float = 3.0) -> np.ndarray:
    """The simplex with every face moved ``margin_m`` outwards: its homothety about the
    incentre by ``1 + margin_m / inradius`` (all faces of a simplex offset alike are its
    homothety about the incentre), so every point within ``margin_m`` of the simplex lies in it.

    A sliver's offset would reach far past its sharp vertices; the ratio is capped so that no
    vertex moves more than ``reach * margin_m`` (the faces then move less than ``margin_m``).
    A degenerate simplex gets every vertex moved ``margin_m`` away from the vertex mean.

    Args:
        simplex: ``(n+1, n)`` vertices, metres.
        margin_m: the offset, metres (>= 0).
        reach: the cap on a vertex's move, in units of ``margin_m``.

    Returns:
        ``(n+1, n)`` vertices of a simplex that contains ``simplex``.
    """
    simplex = np.asarray(simplex, dtype=float)
    if margin_m <= 0:
        return simplex
    frame = frame_of(simplex)
    if frame is None:
        centre = simplex.mean(axis=0)
        out = simplex - centre
        norm = np.linalg.norm(out, axis=1, keepdims=True)
        return centre + out * (1.0 + margin_m / np.where(norm > 0, norm, 1.0))
    _, inverse = frame
    # |grad lambda_i| = 1 / (height of vertex i over its face): the incentre weights
    grads = np.vstack([-inverse.sum(axis=0), inverse])
    g = np.linalg.norm(grads, axis=1)
    centre = (g[:, None] * simplex).sum(axis=0) / g.sum()
    spokes = simplex - centre
    ratio = margin_m * g.sum()  # margin / inradius
    longest = float(np.linalg.norm(spokes, axis=1).max())
    ratio = min(ratio, reach * margin_m / longest)
    return simplex + ratio * spokes


#: With a lower bound of zero on the weights, a target still counts for a zone only this far
#: inside it (in barycentric coordinate): strictly inside.
STRICT_MIN = 1e-9


#: A target's share of its mass in a zone grows linearly from nothing where its smallest
#: barycentric coordinate there is ``epsilon`` to all of it ``COUNT_RAMP`` further in.
COUNT_RAMP = 0.1


def membership(coords: np.ndarray, epsilon: float) -> np.ndarray:
    """The share of each target's mass that counts for a zone, from its barycentric coordinates
    ``(P, n+1)`` there: ``(P,)`` in [0, 1], nothing at or within ``epsilon`` of a face, all of it
    from ``epsilon + COUNT_RAMP`` in, linear between.

    A zone's centroid is then continuous in its vertices: a target crossing a face as the
    in-neighbours move brings its mass in gradually, so a follower does not jump between a
    target's point and a regenerated centroid metres away as its zone sweeps past the target.
    """
    low = max(float(epsilon), STRICT_MIN)
    return np.clip((np.asarray(coords).min(axis=-1) - low) / COUNT_RAMP, 0.0, 1.0)


def counted(coords: np.ndarray, epsilon: float) -> np.ndarray:
    """Which targets count for a zone at all, from their barycentric coordinates ``(P, n+1)``
    there: those whose every coordinate exceeds ``epsilon`` (and zero), ``(P,)`` bool; the
    targets with a positive :func:`membership`.

    So a target on a zone's face, on its vertex (a parent's point that was a single target) or
    within ``epsilon`` of a face counts for no zone: two zones never share a target, a zone's
    centroid always lies where every weight is at least ``epsilon`` (the weight QP's feasible
    set), and no follower plans on its in-neighbour's point. The planner, the dry run, the
    bridges and the world sensor all use this rule.
    """
    return np.asarray(coords).min(axis=-1) > max(float(epsilon), STRICT_MIN)


def barycentric_in(points: np.ndarray, simplex: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of ``(P, n)`` points in one ``(n+1, n)`` simplex: ``(P, n+1)``."""
    origin, inverse, ok = simplex_frames(np.asarray(simplex, dtype=float)[None])
    if not ok[0]:
        raise GeometryError("simplex is degenerate")
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    return barycentric(pts, np.repeat(origin, len(pts), 0), np.repeat(inverse, len(pts), 0))


def inside(coords: np.ndarray, tol: float = INSIDE_TOL) -> np.ndarray:
    """``(P,)`` True where barycentric coordinates ``(P, n+1)`` lie in the closed simplex."""
    return (coords >= -tol).all(axis=1)


def simplex_volume(simplex: np.ndarray) -> float:
    """Volume (area for n = 2) of one ``(n+1, n)`` simplex, in m^n."""
    simplex = np.asarray(simplex, dtype=float)
    n = simplex.shape[1]
    return abs(float(np.linalg.det(simplex[1:] - simplex[0]))) / math.factorial(n)


def check_polygon(boundary_xy: np.ndarray, core_xy: np.ndarray) -> None:
    """Validate a leading polygon for n = 2.

    Args:
        boundary_xy: ``(N_B, 2)`` vertices in metres, counter-clockwise.
        core_xy: ``(2,)`` the core leader's position.

    Raises:
        GeometryError: fewer than 3 vertices, not finite, clockwise, not strictly convex (a
            reflex or collinear vertex), or a core not strictly inside.
    """
    b = np.asarray(boundary_xy, dtype=float)
    c = np.asarray(core_xy, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2 or len(b) < 3:
        raise GeometryError("the leading polygon needs at least 3 vertices [x, y]")
    if c.shape != (2,):
        raise GeometryError("the core must be a point [x, y]", part="core")
    if not (np.isfinite(b).all() and np.isfinite(c).all()):
        raise GeometryError("coordinates must be finite numbers")
    scale = float(np.ptp(b, axis=0).max())
    if scale <= 0:
        raise GeometryError("the leading polygon has zero size")
    prev = np.roll(b, 1, axis=0)
    nxt = np.roll(b, -1, axis=0)
    cross = (b[:, 0] - prev[:, 0]) * (nxt[:, 1] - b[:, 1]) - (b[:, 1] - prev[:, 1]) * (nxt[:, 0] - b[:, 0])
    tol = 1e-9 * scale**2
    area2 = float(np.sum(b[:, 0] * nxt[:, 1] - nxt[:, 0] * b[:, 1]))
    if area2 < 0 and (cross < -tol).all():
        raise GeometryError("the leading polygon is clockwise; list its vertices counter-clockwise")
    for k, value in enumerate(cross):
        if abs(value) <= tol:
            raise GeometryError(f"vertex {k + 1} of the leading polygon is collinear with its neighbours")
        if value < 0:
            raise GeometryError(f"the leading polygon is not convex (reflex at vertex {k + 1})")
    # a strictly convex CCW polygon that winds once has total turning 2*pi
    turn = np.arctan2(cross, ((b - prev) * (nxt - b)).sum(1)).sum()
    if abs(turn - 2 * math.pi) > 1e-6:
        raise GeometryError("the leading polygon is not simple (its edges cross)")
    edge = nxt - b
    side = edge[:, 0] * (c[1] - b[:, 1]) - edge[:, 1] * (c[0] - b[:, 0])
    if (side <= tol).any():
        k = int(np.argmin(side))
        raise GeometryError(
            f"the core is not strictly inside the leading polygon (edge {k + 1})", part="core"
        )


def hull_faces(vertices: np.ndarray) -> np.ndarray:
    """Triangulated boundary of a convex polyhedron, outward oriented.

    Args:
        vertices: ``(N_B, 3)`` vertex positions in metres; every one must be a hull vertex.

    Returns:
        ``(F, 3)`` vertex indices of each boundary triangle, counter-clockwise seen from outside.

    Raises:
        GeometryError: fewer than 4 vertices, coplanar vertices, or a vertex inside the hull.
    """
    from scipy.spatial import ConvexHull, QhullError

    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
        raise GeometryError("the leading polyhedron needs at least 4 vertices [x, y, z]")
    if not np.isfinite(v).all():
        raise GeometryError("coordinates must be finite numbers")
    try:
        hull = ConvexHull(v, qhull_options="Qt")
    except QhullError as exc:
        raise GeometryError("the leading polyhedron is flat (its vertices are coplanar)") from exc
    missing = sorted(set(range(len(v))) - set(hull.vertices.tolist()))
    if missing:
        raise GeometryError(f"vertex {missing[0] + 1} of the leading polyhedron is not on its hull")
    faces = hull.simplices.copy()
    centre = v.mean(axis=0)
    for f in faces:
        a, b, c = v[f]
        if np.dot(np.cross(b - a, c - a), a - centre) < 0:
            f[1], f[2] = f[2], f[1]
    return faces


def check_polyhedron(vertices: np.ndarray, core: np.ndarray, faces: np.ndarray) -> None:
    """Validate a leading polyhedron for n = 3: the core must be strictly inside every face.

    Args:
        vertices: ``(N_B, 3)``; core: ``(3,)``; faces: ``(F, 3)`` outward-oriented triangles.
    """
    v = np.asarray(vertices, dtype=float)
    c = np.asarray(core, dtype=float)
    if c.shape != (3,) or not np.isfinite(c).all():
        raise GeometryError("the core must be a finite point [x, y, z]", part="core")
    scale = float(np.ptp(v, axis=0).max())
    for k, (a, b, d) in enumerate(faces):
        normal = np.cross(v[b] - v[a], v[d] - v[a])
        if np.dot(normal, c - v[a]) >= -1e-9 * scale**3:
            raise GeometryError(
                f"the core is not strictly inside the leading polyhedron (face {k + 1})", part="core"
            )
