"""Gaussian-smoothing regeneration of the targets of a zone that holds none.

The paper (Assumption 4) needs every zone to hold targets; where one does not, it smooths the
target set with Gaussians and discretizes the result uniformly. We do that per zone: the zone is
covered by a uniform barycentric lattice of strictly interior points, each carrying the smoothed
intensity ``sum_h T_h N(x; d_h, sigma^2 I)`` (normalized so the largest is 1), and those points
stand in for the missing targets. Their centroid is strictly inside the zone by construction.
Each lattice point sums the Gaussians of its ``neighbours`` nearest targets (a k-d tree query,
so the cost does not grow with the target set), in log space, so a zone far from every target
still gets a defined answer (the lattice points nearest the mass dominate) instead of 0/0.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=16)
def lattice(dim: int, resolution: int) -> np.ndarray:
    """Barycentric coordinates of a uniform lattice strictly inside a simplex.

    Args:
        dim: ``n``.
        resolution: lattice points per edge minus one (k); the lattice has
            ``C(k + n, n)`` points.

    Returns:
        ``(L, n+1)`` coordinates, every one > 0, rows summing to 1.
    """
    k = int(resolution)
    grids = np.indices((k + 1,) * dim).reshape(dim, -1).T
    grids = grids[grids.sum(1) <= k]
    m = np.column_stack([k - grids.sum(1), grids]).astype(float)
    alpha = 0.5
    out = (m + alpha) / (k + (dim + 1) * alpha)
    out.setflags(write=False)
    return out


class Regenerator:
    """Regenerated targets for empty zones, against one target set.

    Args:
        points: ``(H, n)`` target coordinates (zone-test frame), metres.
        intensity: ``(H,)`` in (0, 1].
        sigma_m: standard deviation of the smoothing Gaussian, metres.
        resolution: lattice resolution (see :func:`lattice`).
        neighbours: how many nearest targets each lattice point's smoothed intensity sums.
    """

    def __init__(
        self,
        points: np.ndarray,
        intensity: np.ndarray,
        sigma_m: float = 2.0,
        resolution: int = 6,
        neighbours: int = 16,
    ) -> None:
        if not sigma_m > 0:
            raise ValueError("sigma_m must be positive")
        self.points = np.asarray(points, dtype=float)
        self.log_intensity = np.log(np.asarray(intensity, dtype=float))
        self.sigma_m = float(sigma_m)
        self.dim = self.points.shape[1]
        self.bary = lattice(self.dim, int(resolution))
        # an unbalanced tree builds twice as fast; worth it only for large sets
        from scipy.spatial import cKDTree  # the sitl's and the dry run's only

        large = len(self.points) > 100_000
        self.tree = cKDTree(self.points, balanced_tree=not large, compact_nodes=not large)
        self.neighbours = min(int(neighbours), len(self.points))

    def _batch(self, simplices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lattice points ``(Z, L, n)`` and their intensities ``(Z, L)`` for a batch of zones."""
        z, _, dim = simplices.shape
        grid = np.einsum("lk,zkn->zln", self.bary, simplices)
        dist, idx = self.tree.query(grid.reshape(-1, dim), k=self.neighbours)
        dist = dist.reshape(len(dist), -1)
        idx = idx.reshape(len(idx), -1)
        logw = self.log_intensity[idx] - dist**2 / (2.0 * self.sigma_m**2)
        top = logw.max(axis=1, keepdims=True)
        log_density = (top[:, 0] + np.log(np.exp(logw - top).sum(axis=1))).reshape(z, -1)
        # far lattice points underflow; keep them representable (and positive) targets
        inten = np.maximum(np.exp(log_density - log_density.max(axis=1, keepdims=True)), np.finfo(float).tiny)
        return grid, inten

    def samples(self, simplex: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Regenerated targets of one zone.

        Args:
            simplex: ``(n+1, n)`` zone vertices.

        Returns:
            ``points`` ``(L, n)`` strictly inside the zone and their ``intensity`` ``(L,)`` in
            (0, 1], the largest being 1.
        """
        grid, inten = self._batch(np.asarray(simplex, dtype=float)[None])
        return grid[0], inten[0]

    def centroids(self, simplices: np.ndarray) -> np.ndarray:
        """Intensity-weighted centroids of the regenerated targets of each zone.

        Args:
            simplices: ``(Z, n+1, n)``, each non-degenerate.

        Returns:
            ``(Z, n)``, each strictly inside its zone.
        """
        simplices = np.asarray(simplices, dtype=float)
        if len(simplices) == 0:
            return np.zeros((0, self.dim))
        grid, inten = self._batch(simplices)
        return np.einsum("zl,zln->zn", inten, grid) / inten.sum(axis=1)[:, None]
