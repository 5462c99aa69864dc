"""The followers' weight learning: the QP of the paper, by OSQP and in closed form.

Follower ``i`` with in-neighbours at ``r_j`` and an observed zone centroid ``rbar_i`` solves

    min_w || sum_j w_j r_j - rbar_i ||^2   s.t.  sum_j w_j = 1,  w_j >= eps

(in the zone-test coordinates: x, y for n = 2). With affinely independent neighbours this is a
projection of ``rbar``'s barycentric coordinates onto the eps-shrunk simplex in the metric the
neighbours define, so a closed form exists: the barycentric coordinates when they are all
>= eps, else the best of the finitely many active sets. Coordinates are centred on the
neighbours and scaled by their spread before solving, which keeps thin zones well conditioned.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np

from covernet import geometry

#: Largest difference in any weight between OSQP's answer and the closed form that is accepted.
AGREEMENT = 1e-6

#: OSQP settings: tight enough to agree with the closed form to ~1e-9 in weight in zones that
#: are not slivers.
OSQP_SETTINGS = dict(
    eps_abs=1e-10, eps_rel=1e-10, polishing=True, verbose=False, max_iter=4000, warm_starting=True
)


def normalize(vertices: np.ndarray, centroid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre and scale zone vertices ``(..., n+1, n)`` and centroids ``(..., n)`` together."""
    centre = vertices.mean(axis=-2, keepdims=True)
    rel = vertices - centre
    scale = np.sqrt((rel**2).sum(-1)).max(-1)
    scale = np.where(scale > 0, scale, 1.0)
    return rel / scale[..., None, None], (centroid - centre[..., 0, :]) / scale[..., None]


@lru_cache(maxsize=8)
def _active_sets(dim: int) -> tuple[tuple[tuple[int, ...], tuple[int, ...]], ...]:
    verts = range(dim + 1)
    out = []
    for size in range(1, dim + 1):
        for active in itertools.combinations(verts, size):
            free = tuple(v for v in verts if v not in active)
            out.append((active, free))
    return tuple(out)


def closed_form_weights(
    vertices: np.ndarray,
    centroid: np.ndarray,
    epsilon: float,
    frames: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Optimal weights of a batch of followers, exactly.

    Args:
        vertices: ``(F, n+1, n)`` in-neighbour positions (zone-test coordinates), metres; every
            zone non-degenerate.
        centroid: ``(F, n)`` observed zone centroids.
        epsilon: the lower bound on every weight, ``0 <= eps < 1/(n+1)``.
        frames: :func:`geometry.simplex_frames` of ``vertices`` if already computed.

    Returns:
        ``(F, n+1)`` weights, each >= eps, rows summing to 1.
    """
    vertices = np.asarray(vertices, dtype=float)
    centroid = np.asarray(centroid, dtype=float)
    _f, k, dim = vertices.shape
    # barycentric coordinates are affine invariant: the raw frames give the unconstrained optimum
    origin, inverse, ok = frames if frames is not None else geometry.simplex_frames(vertices)
    best = geometry.barycentric(centroid, origin, inverse)
    best[~ok] = 1.0 / k
    done = (best >= epsilon).all(axis=1) | ~ok
    if done.all():
        return best
    todo = np.flatnonzero(~done)
    a_t, b_t = normalize(vertices[todo], centroid[todo])
    best_cost = np.full(len(todo), np.inf)
    best_w = np.full((len(todo), k), 1.0 / k)
    for active, free in _active_sets(dim):
        m = len(free)
        rhs_b = b_t - epsilon * a_t[:, list(active), :].sum(1)  # (T, n)
        total = 1.0 - epsilon * len(active)
        w = np.full((len(todo), k), epsilon)
        if m == 1:
            w[:, free[0]] = total
        else:
            af = a_t[:, list(free), :]  # (T, m, n): rows are free vertices
            gram = np.einsum("tin,tjn->tij", af, af)
            kkt = np.zeros((len(todo), m + 1, m + 1))
            kkt[:, :m, :m] = 2 * gram
            kkt[:, :m, m] = 1.0
            kkt[:, m, :m] = 1.0
            rhs = np.zeros((len(todo), m + 1))
            rhs[:, :m] = 2 * np.einsum("tin,tn->ti", af, rhs_b)
            rhs[:, m] = total
            sol = _solve(kkt, rhs)
            w[:, list(free)] = sol[:, :m]
        feasible = (w[:, list(free)] >= epsilon - 1e-12).all(axis=1)
        resid = np.einsum("tk,tkn->tn", w, a_t) - b_t
        cost = np.where(feasible, (resid**2).sum(1), np.inf)
        better = cost < best_cost
        best_cost[better] = cost[better]
        best_w[better] = w[better]
    best_w = np.maximum(best_w, epsilon)
    best_w /= best_w.sum(axis=1, keepdims=True)
    best[todo] = best_w
    return best


def closed_form_single(
    vertices: np.ndarray, centroid: np.ndarray, epsilon: float, frame: tuple[np.ndarray, np.ndarray]
) -> np.ndarray:
    """:func:`closed_form_weights` for one follower, with its zone's frame from
    :func:`geometry.frame_of`: ``(n+1,)`` weights."""
    origin, inverse = frame
    tail = inverse @ (np.asarray(centroid, dtype=float) - origin)
    w = np.concatenate([[1.0 - tail.sum()], tail])
    if (w >= epsilon).all():
        return w
    return closed_form_weights(
        np.asarray(vertices, dtype=float)[None], np.asarray(centroid, dtype=float)[None], epsilon
    )[0]


def _solve(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Batched solve that falls back to least squares for a singular system."""
    try:
        return np.linalg.solve(matrix, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.stack([np.linalg.lstsq(m, r, rcond=None)[0] for m, r in zip(matrix, rhs, strict=True)])


class WeightQP:
    """One follower's weight QP on OSQP, set up once and warm-started at every solve.

    Args:
        dim: ``n``.
        epsilon: lower bound on every weight.
    """

    def __init__(self, dim: int, epsilon: float) -> None:
        # OSQP needs scipy: loaded only by the agents that solve with it
        import osqp
        import scipy.sparse as sp

        k = dim + 1
        if not 0 <= epsilon < 1.0 / k:
            raise ValueError(f"epsilon must lie in [0, 1/{k})")
        self.dim = dim
        self.epsilon = float(epsilon)
        self._triu = np.triu_indices(k)
        pattern = sp.csc_matrix(np.triu(np.ones((k, k))))
        cons = sp.csc_matrix(np.vstack([np.ones((1, k)), np.eye(k)]))
        lower = np.concatenate([[1.0], np.full(k, epsilon)])
        upper = np.ones(k + 1)
        self._solved = osqp.SolverStatus.OSQP_SOLVED
        self._solver = osqp.OSQP()
        self._solver.setup(pattern, np.zeros(k), cons, lower, upper, **OSQP_SETTINGS)
        # CSC of an upper triangle stores column by column, rows ascending
        cols = [(i, j) for j in range(k) for i in range(j + 1)]
        self._px_rows = np.array([c[0] for c in cols])
        self._px_cols = np.array([c[1] for c in cols])
        self.replaced = 0

    def solve(
        self, vertices: np.ndarray, centroid: np.ndarray, frame: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, bool]:
        """Weights for one decision, cross-checked against the closed form.

        OSQP's tolerances are relative to the problem's scale, so in a sliver zone (aspect
        ratio below ~1e-3), or warm-started from a very different zone, it can report success
        some 1e-5 away from the optimum. It then solves again from the closed form; if it still
        disagrees the exact closed form stands in.

        Args:
            vertices: ``(n+1, n)`` in-neighbour positions (zone-test coordinates), non-degenerate.
            centroid: ``(n,)`` observed centroid.
            frame: the zone's :func:`geometry.frame_of`, if already computed.

        Returns:
            ``(n+1,)`` weights, and True when they are OSQP's (solved, and within
            ``AGREEMENT`` of the closed form); False when the closed form replaced them (counted
            in ``replaced``).
        """
        vertices = np.asarray(vertices, float)
        centroid = np.asarray(centroid, float)
        a, b = normalize(vertices, centroid)
        gram = 2.0 * a @ a.T
        self._solver.update(Px=gram[self._px_rows, self._px_cols], q=-2.0 * a @ b)
        frame = frame if frame is not None else geometry.frame_of(vertices)
        if frame is None:
            exact = closed_form_weights(vertices[None], centroid[None], self.epsilon)[0]
        else:
            exact = closed_form_single(vertices, centroid, self.epsilon, frame)
        w = self._osqp()
        if w is None or np.abs(w - exact).max() > AGREEMENT:
            # a warm start from a very different zone can stop inside OSQP's tolerance but off
            # the optimum: solve again from the closed form, which OSQP then confirms or not
            self._solver.warm_start(x=exact)
            w = self._osqp()
        if w is None or np.abs(w - exact).max() > AGREEMENT:
            self.replaced += 1
            return exact, False
        return w, True

    def _osqp(self) -> np.ndarray | None:
        res = self._solver.solve(raise_error=False)
        if res.info.status_val != self._solved or not np.isfinite(res.x).all():
            return None
        w = np.maximum(np.asarray(res.x, dtype=float), self.epsilon)
        return w / w.sum()
