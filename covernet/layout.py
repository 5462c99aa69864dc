"""Where vehicles start: spawn layouts in the map frame."""

from __future__ import annotations

import math

import numpy as np

#: Above this many agents the grid is handed out by sorting instead of an optimal assignment.
ASSIGN_LIMIT = 2500


def grid_positions(count: int, spacing_m: float, origin_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """A compact grid of ``count`` points, row by row from the south-west, centred on an origin.

    Args:
        count: number of vehicles.
        spacing_m: distance between neighbouring grid points, metres (> 0).
        origin_xy: the grid's centre, map frame (x east, y north), metres.

    Returns:
        ``(count, 2)`` horizontal positions; row ``k`` is vehicle ``k + 1``.
    """
    cols = max(1, math.ceil(math.sqrt(count)))
    rows = math.ceil(count / cols)
    k = np.arange(count)
    xy = np.column_stack([k % cols, k // cols]).astype(float) * spacing_m
    xy -= np.array([(cols - 1) * spacing_m / 2, (rows - 1) * spacing_m / 2])
    return xy + np.asarray(origin_xy, dtype=float)


def reference_positions(network) -> np.ndarray:
    """The target-agnostic reference configuration: each follower at the vertex mean of the
    simplex of its in-neighbours' reference positions (Algorithm 1 on a uniform density).

    Returns:
        ``(N, 3)`` map-frame positions, row ``i - 1`` agent ``i``.
    """
    ref = np.zeros((network.n_agents, 3))
    ref[: network.n_boundary + 1] = network.leader_positions
    first = network.first_follower
    for row, nbrs in enumerate(network.in_neighbours):
        ref[first + row - 1] = ref[nbrs - 1].mean(axis=0)
    return ref


def reference_grid(network, spacing_m: float, origin_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """A compact grid whose cells are handed out so that the fleet keeps the shape of its
    reference configuration.

    The reference configuration is scaled into the grid's extent and every agent gets a cell by
    a minimum-total-squared-distance assignment (sorting into rows of the grid above
    ``ASSIGN_LIMIT`` agents), so that transit from the grid to the plan is nearly a uniform
    expansion and paths cross little. No target knowledge is used.

    Returns:
        ``(N, 2)`` horizontal spawn positions, row ``i - 1`` agent ``i``.
    """
    from scipy.optimize import linear_sum_assignment

    count = network.n_agents
    cells = grid_positions(count, spacing_m, origin_xy)
    ref = reference_positions(network)[:, :2]
    lo, hi = ref.min(0), ref.max(0)
    c_lo, c_hi = cells.min(0), cells.max(0)
    scaled = c_lo + (ref - lo) / np.where(hi > lo, hi - lo, 1.0) * (c_hi - c_lo)
    out = np.empty((count, 2))
    if count <= ASSIGN_LIMIT:
        cost = ((scaled[:, None, :] - cells[None, :, :]) ** 2).sum(-1)
        agents, chosen = linear_sum_assignment(cost)
        out[agents] = cells[chosen]
        return out
    cols = max(1, math.ceil(math.sqrt(count)))
    by_north = np.lexsort((scaled[:, 0], scaled[:, 1]))
    for start in range(0, count, cols):
        row_agents = by_north[start : start + cols]
        row_agents = row_agents[np.argsort(scaled[row_agents, 0], kind="stable")]
        out[row_agents] = cells[start : start + len(row_agents)]
    return out
