"""Which targets lie in which zone: a uniform-grid index of the targets, queried by simplices.

One query answers many zones at once (every follower of a layer, or of the fleet), so planning,
the whole-fleet dry run and the simulated sensor all use the same code.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from covernet import geometry


@dataclass(frozen=True)
class ZoneHits:
    """Targets found in a batch of zones.

    Attributes:
        owner: ``(K,)`` index of the zone of each hit.
        index: ``(K,)`` index of the target (into the indexed target arrays).
        coords: ``(K, n+1)`` the target's barycentric coordinates in its zone.
    """

    owner: np.ndarray
    index: np.ndarray
    coords: np.ndarray


class TargetIndex:
    """A CSR grid over target points in ``R^n``.

    Args:
        points: ``(H, n)`` target coordinates in metres (for n = 2 the horizontal x, y).
        intensity: ``(H,)`` in (0, 1].
        per_cell: the average number of targets a cell should hold.
    """

    def __init__(self, points: np.ndarray, intensity: np.ndarray, per_cell: float = 4.0) -> None:
        self.points = np.ascontiguousarray(points, dtype=float)
        self.intensity = np.ascontiguousarray(intensity, dtype=float)
        _h, n = self.points.shape
        self.dim = n
        self.lo = self.points.min(axis=0)
        self._per_cell = per_cell
        self._grid_built = False
        self._x_order: np.ndarray | None = None

    def _build_grid(self) -> None:
        """The CSR grid, built on the first query that needs it."""
        h = len(self.points)
        span = self.points.max(axis=0) - self.lo
        # axes along which the targets are flat (all z equal: targets on the ground) get one cell
        thick = span > 1e-9 * max(float(span.max()), 1.0)
        cells_wanted = max(1.0, h / self._per_cell)
        if thick.any():
            side = float(np.prod(span[thick]) / cells_wanted) ** (1.0 / int(thick.sum()))
            side = max(side, float(span.max()) / 4096, 1e-9)
        else:
            side = 1.0
        self.cell_m = side
        self.dims = np.where(thick, np.ceil(span / side).astype(np.int64) + 1, 1)
        cell = self._cell_of(self.points)
        flat = np.ravel_multi_index(tuple(cell.T), tuple(self.dims))
        order = np.argsort(flat, kind="stable")
        self.order = order
        self.sorted_points = self.points[order]
        self.sorted_intensity = self.intensity[order]
        counts = np.bincount(flat, minlength=int(np.prod(self.dims)))
        self.cell_start = np.concatenate([[0], np.cumsum(counts)])
        self._grid_built = True

    def __len__(self) -> int:
        return len(self.points)

    def _cell_of(self, xyz: np.ndarray) -> np.ndarray:
        raw = np.floor((xyz - self.lo) / self.cell_m)
        return np.clip(raw, 0, self.dims - 1).astype(np.int64)

    def query(
        self,
        simplices: np.ndarray,
        frames: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        tol: float = geometry.INSIDE_TOL,
    ) -> ZoneHits:
        """Targets inside each closed simplex.

        Args:
            simplices: ``(Z, n+1, n)`` zone vertices, metres.
            frames: :func:`geometry.simplex_frames` of ``simplices`` if already computed.
            tol: barycentric tolerance of the inside test.

        Returns:
            The hits; degenerate zones get none.
        """
        simplices = np.asarray(simplices, dtype=float)
        z, _, n = simplices.shape
        origin, inverse, ok = frames if frames is not None else geometry.simplex_frames(simplices)
        if z == 1 and len(self.points) > STRIP_MIN_TARGETS:
            return self._strip(simplices[0], origin, inverse, ok, tol)
        if z <= DENSE_ZONES:
            mask, coords = self._dense(origin, inverse, ok, tol)
            owner, h_idx = np.nonzero(mask)
            tail = coords[:, owner, h_idx].T
            return ZoneHits(owner, h_idx, np.column_stack([1.0 - tail.sum(1), tail]))
        hits = []
        for owner, idx in self._candidates(simplices, ok):
            coords = geometry.barycentric(self.sorted_points[idx], origin, inverse, owner)
            keep = geometry.inside(coords, tol)
            hits.append((owner[keep], self.order[idx[keep]], coords[keep]))
        if not hits:
            return ZoneHits(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, n + 1)))
        return ZoneHits(*(np.concatenate([h[i] for h in hits]) for i in range(3)))

    def _strip(
        self, simplex: np.ndarray, origin: np.ndarray, inverse: np.ndarray, ok: np.ndarray, tol: float
    ) -> ZoneHits:
        """One zone ``(n+1, n)`` in a large world (the sensor's question): only the targets in
        the strip of its x extent, found by bisection of the targets sorted by x, are tested
        (tens of microseconds, where the grid's many-zone bookkeeping costs half a millisecond)."""
        n = self.dim
        if not ok[0]:
            return ZoneHits(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, n + 1)))
        if self._x_order is None:
            self._x_order = np.argsort(self.points[:, 0], kind="stable")
            self._x_sorted = self.points[self._x_order, 0]
        lo, hi = simplex.min(axis=0), simplex.max(axis=0)
        pad = 1e-6 * (1.0 + float((hi - lo).max()))  # wider than the inside test's tolerance
        a, b = np.searchsorted(self._x_sorted, [lo[0] - pad, hi[0] + pad], side="left")
        idx = self._x_order[a:b]
        pts = self.points[idx]
        idx = idx[((pts >= lo - pad) & (pts <= hi + pad)).all(axis=1)]
        coords = geometry.barycentric(self.points[idx], origin, inverse, np.zeros(len(idx), np.int64))
        keep = geometry.inside(coords, tol)
        idx, coords = idx[keep], coords[keep]
        order = np.argsort(idx)
        return ZoneHits(np.zeros(len(idx), np.int64), idx[order], coords[order])

    def _candidates(self, simplices: np.ndarray, ok: np.ndarray):
        """Chunks ``(owner, sorted index)`` of the targets in the grid cells each zone covers
        (a superset of its targets), at most about ``QUERY_CHUNK`` at a time."""
        _z, _, n = simplices.shape
        if not self._grid_built:
            self._build_grid()
        lo_s = simplices.min(axis=1)
        hi_s = simplices.max(axis=1)
        hi_grid = self.lo + self.dims * self.cell_m
        live = ok & (hi_s >= self.lo).all(1) & (lo_s <= hi_grid).all(1)
        zones = np.flatnonzero(live)
        if len(zones) == 0:
            return
        c_lo = self._cell_of(lo_s[zones])
        c_hi = self._cell_of(hi_s[zones])
        ext = c_hi - c_lo + 1  # (Zl, n)
        # one run of consecutive cells per combination of the leading axes
        runs = np.prod(ext[:, :-1], axis=1)
        run_zone = np.repeat(np.arange(len(zones)), runs)
        first = np.repeat(np.cumsum(runs) - runs, runs)
        r = np.arange(len(run_zone)) - first
        lead = np.empty((len(run_zone), n - 1), dtype=np.int64)
        for axis in range(n - 2, -1, -1):
            size = ext[run_zone, axis]
            lead[:, axis] = c_lo[run_zone, axis] + r % size
            r //= size
        strides = np.array([int(np.prod(self.dims[a + 1 :])) for a in range(n)], dtype=np.int64)
        base = (lead * strides[:-1]).sum(1) if n > 1 else np.zeros(len(run_zone), np.int64)
        y_lo = c_lo[run_zone, -1]
        y_hi = c_hi[run_zone, -1]
        if n == 2:
            # scan conversion: within its column, a triangle spans only part of its bounding box
            y_lo, y_hi = self._column_span(simplices[zones[run_zone]], lead[:, 0], y_lo, y_hi)
        cell_a = base + y_lo
        cell_b = base + np.maximum(y_hi + 1, y_lo)
        t_a = self.cell_start[cell_a]
        t_b = self.cell_start[cell_b]
        length = t_b - t_a
        total = int(length.sum())
        if total == 0:
            return
        ends = np.cumsum(length)
        cuts = np.searchsorted(ends, np.arange(QUERY_CHUNK, total, QUERY_CHUNK), side="left")
        bounds = np.unique(np.concatenate([[0], np.minimum(cuts + 1, len(length)), [len(length)]]))
        for a, b in itertools.pairwise(bounds):
            seg_len = length[a:b]
            seg_total = int(seg_len.sum())
            if seg_total == 0:
                continue
            owner = zones[np.repeat(run_zone[a:b], seg_len)]
            offset = np.repeat(t_a[a:b] - (np.cumsum(seg_len) - seg_len), seg_len)
            yield owner, np.arange(seg_total) + offset

    def _column_span(
        self, tri: np.ndarray, column: np.ndarray, y_lo: np.ndarray, y_hi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The y cells a triangle ``(R, 3, 2)`` covers within grid column ``column`` ``(R,)``,
        clipped to its bounding box's ``[y_lo, y_hi]``."""
        x0 = self.lo[0] + column * self.cell_m
        x1 = x0 + self.cell_m
        pad = 1e-9 * self.cell_m
        x0, x1 = x0 - pad, x1 + pad
        cand_lo = np.full(len(tri), np.inf)
        cand_hi = np.full(len(tri), -np.inf)
        xs, ys = tri[:, :, 0], tri[:, :, 1]
        for j in range(3):
            hit = (xs[:, j] >= x0) & (xs[:, j] <= x1)
            cand_lo = np.where(hit, np.minimum(cand_lo, ys[:, j]), cand_lo)
            cand_hi = np.where(hit, np.maximum(cand_hi, ys[:, j]), cand_hi)
            k = (j + 1) % 3
            xa, xb, ya, yb = xs[:, j], xs[:, k], ys[:, j], ys[:, k]
            dx = xb - xa
            for xc in (x0, x1):
                crosses = ((xa - xc) * (xb - xc) <= 0) & (dx != 0)
                with np.errstate(invalid="ignore", divide="ignore"):
                    y = ya + (xc - xa) * (yb - ya) / np.where(dx != 0, dx, 1.0)
                cand_lo = np.where(crosses, np.minimum(cand_lo, y), cand_lo)
                cand_hi = np.where(crosses, np.maximum(cand_hi, y), cand_hi)
        found = np.isfinite(cand_lo)
        pad_y = 1e-9 * self.cell_m
        lo_cell = np.floor((cand_lo - pad_y - self.lo[1]) / self.cell_m)
        hi_cell = np.floor((cand_hi + pad_y - self.lo[1]) / self.cell_m)
        new_lo = np.where(found, np.maximum(lo_cell, y_lo), y_hi + 1).astype(np.int64)
        new_hi = np.where(found, np.minimum(hi_cell, y_hi), y_hi).astype(np.int64)
        # a span wholly outside the box becomes the empty run [y_lo, y_lo - 1]
        new_hi = np.maximum(new_hi, y_lo - 1)
        return np.minimum(new_lo, new_hi + 1), new_hi

    def _dense(self, origin: np.ndarray, inverse: np.ndarray, ok: np.ndarray, tol: float) -> tuple:
        """Every target against every zone: ``mask`` ``(Z, H)`` and coordinates ``1..n``
        ``(n, Z, H)``."""
        n = self.dim
        z = len(origin)
        h = len(self.points)
        coords = np.empty((n, z, h))
        mask = np.broadcast_to(ok[:, None], (z, h)).copy()
        total = np.zeros((z, h))
        pts_t = np.ascontiguousarray(self.points.T)
        for i in range(n):
            # coordinate i + 1 of every target in every zone: one small GEMM
            coord = coords[i]
            np.matmul(inverse[:, i, :], pts_t, out=coord)
            coord -= np.einsum("zj,zj->z", inverse[:, i, :], origin)[:, None]
            mask &= coord >= -tol
            total += coord
        mask &= total <= 1.0 + tol
        return mask, coords

    def _sparse_sums(
        self,
        simplices: np.ndarray,
        origin: np.ndarray,
        inverse: np.ndarray,
        ok: np.ndarray,
        normalization: str,
        tol: float = geometry.INSIDE_TOL,
        epsilon: float | None = None,
    ) -> tuple:
        """Zone sums through the grid, a chunk at a time, never holding every hit (a target
        counts where its coordinates are all >= ``-tol``, with its :func:`geometry.membership`
        share when ``epsilon`` is given)."""
        z, _, n = simplices.shape
        mass = np.zeros(z)
        count = np.zeros(z, dtype=np.int64)
        shares = np.zeros(z)
        moment = np.zeros((z, n))
        for owner, idx in self._candidates(simplices, ok):
            pts = self.sorted_points[idx]
            keep = np.ones(len(idx), dtype=bool)
            total = np.zeros(len(idx))
            lowest = np.full(len(idx), np.inf)
            for i in range(n):
                coord = inverse[owner, i, 0] * (pts[:, 0] - origin[owner, 0])
                for j in range(1, n):
                    coord += inverse[owner, i, j] * (pts[:, j] - origin[owner, j])
                keep &= coord >= -tol
                total += coord
                np.minimum(lowest, coord, out=lowest)
            keep &= total <= 1.0 + tol
            if epsilon is None:
                share = np.ones(int(keep.sum()))
            else:
                share = geometry.membership(np.minimum(lowest, 1.0 - total)[keep, None], epsilon)
                keep[keep] = share > 0.0
                share = share[share > 0.0]
            o = owner[keep]
            t = self.sorted_intensity[idx[keep]] * share
            mass += np.bincount(o, weights=t, minlength=z)
            count += np.bincount(o, minlength=z)
            shares += np.bincount(o, weights=share, minlength=z)
            for axis in range(n):
                moment[:, axis] += np.bincount(o, weights=t * pts[keep, axis], minlength=z)
        return _centroid(moment, mass, count, shares, normalization)

    def zone_mass(self, hits: ZoneHits, n_zones: int, normalization: str = "weighted") -> tuple:
        """Mass centroids of the targets in each zone, from :meth:`query`'s hits.

        Args:
            hits: from :meth:`query`.
            n_zones: ``Z``.
            normalization: ``"weighted"`` divides ``sum T_h d_h`` by ``sum T_h``; ``"count"`` by
                the number of targets (the paper's Eq. for ``p_i``).

        Returns:
            ``centroid`` ``(Z, n)`` (NaN where the zone holds no target), ``count`` ``(Z,)`` int,
            ``mass`` ``(Z,)`` the sum of intensities and ``share`` ``(Z,)`` the targets' worth
            (here the count).
        """
        n = self.dim
        t = self.intensity[hits.index]
        mass = np.bincount(hits.owner, weights=t, minlength=n_zones)
        count = np.bincount(hits.owner, minlength=n_zones)
        moment = np.empty((n_zones, n))
        pts = self.points[hits.index]
        for axis in range(n):
            moment[:, axis] = np.bincount(hits.owner, weights=t * pts[:, axis], minlength=n_zones)
        return _centroid(moment, mass, count, count.astype(float), normalization)

    def centroids(
        self,
        simplices: np.ndarray,
        frames: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        normalization: str = "weighted",
        epsilon: float | None = None,
    ) -> tuple:
        """Mass centroids of the targets in each zone (see :meth:`zone_mass`).

        Args:
            epsilon: count each target with its :func:`geometry.membership` share (nothing
                within this of a face); None counts the closed zone, every target whole.

        Returns:
            ``centroid`` ``(Z, n)`` of the counted mass (NaN where nothing counts), ``count``
            ``(Z,)`` the targets that count at all, ``mass`` ``(Z,)`` their share-weighted
            intensity and ``share`` ``(Z,)`` their shares' sum (the zone's targets' worth; a
            zone under 1 blends in its regeneration, :func:`blend_regeneration`).

        Small problems (zones x targets under ``DENSE_LIMIT``) test every target against every
        zone with two matrix products; larger ones go through the grid (:meth:`query`).
        """
        simplices = np.asarray(simplices, dtype=float)
        frames = frames if frames is not None else geometry.simplex_frames(simplices)
        z = len(simplices)
        origin, inverse, ok = frames
        tol = geometry.INSIDE_TOL if epsilon is None else -max(float(epsilon), geometry.STRICT_MIN)
        if z * len(self.points) > DENSE_LIMIT:
            return self._sparse_sums(simplices, origin, inverse, ok, normalization, tol, epsilon)
        mask, coords = self._dense(origin, inverse, ok, tol)
        if epsilon is None:
            share = mask.astype(float)
        else:
            lowest = np.minimum(coords.min(axis=0), 1.0 - coords.sum(axis=0))
            share = np.where(mask, geometry.membership(lowest[..., None], epsilon), 0.0)
            mask = share > 0.0
        weighted = share * self.intensity[None, :]
        mass = weighted.sum(axis=1)
        count = np.count_nonzero(mask, axis=1)
        moment = weighted @ self.points
        return _centroid(moment, mass, count, share.sum(axis=1), normalization)


#: Candidates one pass of :meth:`TargetIndex.query` tests at a time (bounds its memory).
QUERY_CHUNK = 2_000_000

#: Up to this many zones, :meth:`TargetIndex.query` tests every target against every zone.
DENSE_ZONES = 16

#: A single zone in a world of more targets than this is answered from an x-sorted strip.
STRIP_MIN_TARGETS = 1000

#: Above this many zone-target pairs, :meth:`TargetIndex.centroids` uses the grid.
DENSE_LIMIT = 200_000


def _centroid(
    moment: np.ndarray, mass: np.ndarray, count: np.ndarray, share: np.ndarray, normalization: str
) -> tuple:
    denom = mass if normalization == "weighted" else share
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = moment / denom[:, None]
    centroid[count == 0] = np.nan
    return centroid, count, mass, share


def centroid_weight(mass: np.ndarray, share: np.ndarray, normalization: str) -> np.ndarray:
    """The denominator of each zone's centroid ``(Z,)``: its counted mass (the weighted form)
    or its targets' worth (the count form)."""
    return mass if normalization == "weighted" else share


def blend_regeneration(
    centroid: np.ndarray, weight: np.ndarray, share: np.ndarray, regenerated: np.ndarray
) -> np.ndarray:
    """Zone centroids with the regeneration making up what a zone lacks of one target's worth.

    ``(sum s T d + (1 - S) c_r) / (W + 1 - S)`` where the shares ``s`` sum to ``S < 1``: a zone
    that counts nothing is its regenerated centroid ``c_r``, one that counts at least a whole
    target is left as it is, and between the two the centroid moves continuously (a hard switch
    between a lone target's point and ``c_r`` kept followers waiting on their in-neighbours).

    Args:
        centroid: ``(Z, n)`` of the counted mass (NaN where nothing counts).
        weight: ``(Z,)`` its denominator (:func:`centroid_weight`).
        share: ``(Z,)`` the shares' sum ``S``.
        regenerated: ``(Z, n)`` the regenerated centroids (used only where ``S < 1``).

    Returns:
        ``(Z, n)``.
    """
    out = np.array(centroid, dtype=float)
    part = share < 1.0
    if part.any():
        rest = 1.0 - share[part]
        w = weight[part]
        moment = np.where(np.isfinite(out[part]), out[part] * w[:, None], 0.0)
        out[part] = (moment + rest[:, None] * regenerated[part]) / (w + rest)[:, None]
    return out


def planar(points: np.ndarray, dim: int) -> np.ndarray:
    """The coordinates the zone test uses: x, y for n = 2 (the horizontal plane), all for n = 3.

    Args:
        points: ``(..., 3)`` map-frame positions.
    """
    return np.asarray(points, dtype=float)[..., :dim]


def index_targets(positions: np.ndarray, intensity: np.ndarray, dim: int) -> TargetIndex:
    """A :class:`TargetIndex` over the zone-test coordinates of ``(H, 3)`` map positions."""
    return TargetIndex(planar(positions, dim), intensity)
