"""Random target maps of the families users bring, seeded, inside a leading polygon.

Algorithm 1 and the separation must hold on maps nobody planned for, so the tests and the bench
fly many of these, not only the built-in shapes. Each family stresses something else:

* ``mixture``: a few Gaussian blobs of mixed widths and weights;
* ``ring``: one to three thin annuli (zones cut by a ring hold few targets, at their edges);
* ``clusters``: several tight clusters (many zones empty, their plan points packed together);
* ``sparse``: a handful of targets in all (zones holding one target, or none);
* ``edges``: targets exactly on the sector spokes, the polygon's edges and the core (targets on
  the zones' shared faces and vertices), over a thin background;
* ``uniform``: a uniform density with a gradient of intensity.

Only n = 2 missions (a horizontal polygon); the targets lie on the ground (z = 0).
"""

from __future__ import annotations

import math

import numpy as np

from covernet.targets import Targets

FAMILIES = ("mixture", "ring", "clusters", "sparse", "edges", "uniform")


def _inside(points: np.ndarray, boundary: np.ndarray, inset_m: float = 0.0) -> np.ndarray:
    """``(P,)`` True where ``(P, 2)`` points lie inside the counter-clockwise convex polygon
    ``(N_B, 2)``, at least ``inset_m`` from every edge."""
    edge = np.roll(boundary, -1, axis=0) - boundary
    length = np.hypot(edge[:, 0], edge[:, 1])
    rel = points[:, None, :] - boundary[None]
    cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
    return (cross / length[None] >= inset_m).all(axis=1)


def _fill(
    rng: np.random.Generator, draw, count: int, boundary: np.ndarray, tries: int = 50
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` points from ``draw(rng, k) -> (xy (k, 2), intensity (k,))`` kept inside the
    polygon (rejection; fewer if the family keeps missing it)."""
    xy_parts, t_parts, have = [], [], 0
    for _ in range(tries):
        xy, t = draw(rng, 2 * (count - have) + 8)
        keep = _inside(xy, boundary, 1e-6)
        xy_parts.append(xy[keep])
        t_parts.append(t[keep])
        have += int(keep.sum())
        if have >= count:
            break
    xy, t = np.vstack(xy_parts)[:count], np.concatenate(t_parts)[:count]
    return xy, t


def random_map(family: str, seed: int, boundary_xy: np.ndarray, core_xy: np.ndarray) -> Targets:
    """One random target map.

    Args:
        family: one of :data:`FAMILIES`.
        seed: the generator's seed; the same (family, seed, polygon) gives the same map.
        boundary_xy: ``(N_B, 2)`` the leading polygon, counter-clockwise, metres.
        core_xy: ``(2,)`` the core leader.

    Returns:
        Targets strictly inside the polygon (on its edges for ``edges``), intensities in (0, 1],
        named ``"<family>-<seed>"``.
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown map family {family!r} (one of {', '.join(FAMILIES)})")
    boundary = np.asarray(boundary_xy, dtype=float)[:, :2]
    core = np.asarray(core_xy, dtype=float)[:2]
    rng = np.random.default_rng([FAMILIES.index(family), int(seed)])
    lo, hi = boundary.min(axis=0), boundary.max(axis=0)
    span = float((hi - lo).max())

    def anywhere(k: int) -> np.ndarray:
        return lo + rng.random((k, 2)) * (hi - lo)

    def centres(k: int) -> np.ndarray:
        pts = anywhere(40 * k)
        return pts[_inside(pts, boundary, 0.08 * span)][:k]

    if family == "mixture":
        k = int(rng.integers(2, 7))
        mu = centres(k)
        sigma = span * rng.uniform(0.02, 0.15, len(mu))
        share = rng.dirichlet(np.ones(len(mu)))
        count = int(rng.integers(200, 900))

        def draw(r, n):
            which = r.choice(len(mu), n, p=share)
            return mu[which] + sigma[which, None] * r.standard_normal((n, 2)), r.uniform(0.2, 1.0, n)

    elif family == "ring":
        k = int(rng.integers(1, 4))
        mu = centres(k) * 0.5 + core * 0.5
        radius = span * rng.uniform(0.08, 0.3, len(mu))
        width = rng.uniform(0.2, 3.0, len(mu))
        count = int(rng.integers(150, 700))

        def draw(r, n):
            which = r.integers(0, len(mu), n)
            angle = r.random(n) * 2 * math.pi
            rad = radius[which] + width[which] * (r.random(n) - 0.5)
            xy = mu[which] + rad[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
            return xy, np.full(n, 1.0)

    elif family == "clusters":
        k = int(rng.integers(3, 11))
        mu = centres(k)
        sigma = rng.uniform(0.2, 2.0, len(mu))
        count = int(rng.integers(60, 400))

        def draw(r, n):
            which = r.integers(0, len(mu), n)
            return mu[which] + sigma[which, None] * r.standard_normal((n, 2)), r.uniform(0.5, 1.0, n)

    elif family == "sparse":
        count = int(rng.integers(3, 60))

        def draw(r, n):
            return anywhere(n), r.uniform(0.1, 1.0, n)

    elif family == "edges":
        spokes = [(core, b) for b in boundary]
        rims = [(a, b) for a, b in zip(boundary, np.roll(boundary, -1, axis=0), strict=True)]
        chosen = [s for s in spokes + rims if rng.random() < 0.6] or spokes[:1]
        count = int(rng.integers(40, 300))
        xy_parts = [np.repeat(core[None], int(rng.integers(1, 4)), axis=0)]
        per = max(2, count // len(chosen))
        for a, b in chosen:
            u = np.sort(rng.random(per))
            xy_parts.append(a + u[:, None] * (b - a))
        xy = np.vstack(xy_parts)
        background = anywhere(int(rng.integers(0, 60)))
        background = background[_inside(background, boundary, 1e-6)]
        xy = np.vstack([xy, background])
        t = rng.uniform(0.3, 1.0, len(xy))
        return _targets(xy, t, f"{family}-{seed}")

    else:  # uniform with a gradient
        count = int(rng.integers(200, 1000))
        direction = rng.standard_normal(2)
        direction /= np.linalg.norm(direction)

        def draw(r, n):
            xy = anywhere(n)
            along = (xy - core) @ direction / span + 0.5
            return xy, np.clip(0.1 + 0.9 * along, 0.05, 1.0)

    xy, t = _fill(rng, draw, count, boundary)
    return _targets(xy, t, f"{family}-{seed}")


def _targets(xy: np.ndarray, intensity: np.ndarray, name: str) -> Targets:
    pos = np.column_stack([xy, np.zeros(len(xy))])
    return Targets(pos, np.clip(intensity, 1e-3, 1.0), name=name)


def map_suite(count: int, boundary_xy: np.ndarray, core_xy: np.ndarray, first_seed: int = 0) -> list[Targets]:
    """``count`` maps cycling through :data:`FAMILIES`, seeds from ``first_seed``."""
    return [
        random_map(FAMILIES[i % len(FAMILIES)], first_seed + i // len(FAMILIES), boundary_xy, core_xy)
        for i in range(count)
    ]
