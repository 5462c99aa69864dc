"""How good a flight was: convergence, separation, locational cost, and a Lloyd baseline."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


def settle_time(t_s: np.ndarray, value: np.ndarray, threshold: float) -> float | None:
    """First time after which ``value`` stays below ``threshold`` to the end.

    Args:
        t_s: ``(T,)`` sample times, seconds, increasing.
        value: ``(T,)``.

    Returns:
        The time of the first sample of the final run below the threshold, or None when the
        last sample is not below it.
    """
    above = np.flatnonzero(~(np.asarray(value) < threshold))
    if len(above) == 0:
        return float(t_s[0])
    last = int(above[-1])
    if last == len(t_s) - 1:
        return None
    return float(t_s[last + 1])


def max_error(positions: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """``(T,)`` largest ``||r_i - p_i||`` over agents, from ``(T, N, 3)`` and ``(N, 3)``."""
    return np.sqrt(((positions - desired[None]) ** 2).sum(-1)).max(-1)


#: An agent off its plan that closed on it slower than this over the flight's last
#: ``STILL_WINDOW_S`` is stalled, not still on its way, m/s.
STILL_M_S = 0.05
STILL_WINDOW_S = 5.0


@dataclass(frozen=True)
class Unsettled:
    """An agent not within the threshold of its desired position at a flight's end.

    Attributes:
        agent: its id (1-based).
        error_m: its final distance to its desired position, metres.
        closing_m_s: how fast that distance fell over the flight's last ``STILL_WINDOW_S``
            (negative: it grew).
        stalled: ``closing_m_s`` is under ``STILL_M_S``: it is not on its way in (held in a
            crowd, circling in place, or waiting on an in-neighbour off its own point).
    """

    agent: int
    error_m: float
    closing_m_s: float
    stalled: bool


def unsettled(
    t_s: np.ndarray, positions: np.ndarray, desired: np.ndarray, threshold_m: float = 0.1
) -> list[Unsettled]:
    """The agents farther than ``threshold_m`` from their desired positions at the end of a
    flight, farthest first.

    Args:
        t_s: ``(T,)`` seconds; positions: ``(T, N, 3)``; desired: ``(N, 3)``.
    """
    final = np.linalg.norm(positions[-1] - desired, axis=-1)
    start = int(np.searchsorted(t_s, t_s[-1] - STILL_WINDOW_S))
    span_s = float(t_s[-1] - t_s[start])
    before = np.linalg.norm(positions[start] - desired, axis=-1)
    closing = (before - final) / span_s if span_s > 0 else np.zeros(len(final))
    off = np.flatnonzero(final > threshold_m)
    off = off[np.lexsort((off, -np.round(final[off], 9)))]  # ties to the nanometre by id
    return [
        Unsettled(int(i) + 1, float(final[i]), float(closing[i]), bool(closing[i] < STILL_M_S)) for i in off
    ]


@dataclass(frozen=True)
class Separation:
    """The closest approach of two agents over a flight."""

    distance_m: float
    t_s: float
    agent_a: int
    agent_b: int


#: Agents within this of each other's altitude are at one level (covernet.separation.BAND_M).
LEVEL_BAND_M = 2.0


def min_separation(
    t_s: np.ndarray, positions: np.ndarray, horizontal: bool = False, band_m: float = LEVEL_BAND_M
) -> Separation:
    """Smallest distance between two agents over time (horizontally: among each agent's 7
    nearest, exact for up to 8 agents and wherever the fleet flies at one level).

    Args:
        t_s: ``(T,)``; positions: ``(T, N, 3)``.
        horizontal: measure in the x, y plane only, between agents at one level (within
            ``band_m`` of each other's altitude), as the sitl's ground truth does.

    Returns:
        The :class:`Separation` (agent ids 1-based).
    """
    best = Separation(float("inf"), float("nan"), 0, 0)
    cols = 2 if horizontal else 3
    n = positions.shape[1]
    k_near = min(n, 8)
    for k in range(len(t_s)):
        pts = positions[k, :, :cols]
        if len(pts) < 2:
            break
        dist, idx = cKDTree(pts).query(pts, k=k_near)
        # coincident agents tie at 0: a point may come back as its own neighbour
        dist = np.where(idx == np.arange(len(pts))[:, None], np.inf, dist)
        if horizontal:
            z = positions[k, :, 2]
            dist = np.where(np.abs(z[idx] - z[:, None]) <= band_m, dist, np.inf)
        flat = int(np.argmin(dist))
        j, c = divmod(flat, dist.shape[1])
        if dist[j, c] < best.distance_m:
            a, b = sorted((j + 1, int(idx[j, c]) + 1))
            best = Separation(float(dist[j, c]), float(t_s[k]), a, b)
    return best


def locational_cost(agents: np.ndarray, points: np.ndarray, intensity: np.ndarray) -> float:
    """``H = (1/|D|) sum_h T_h min_i ||d_h - r_i||^2``.

    Args:
        agents: ``(N, n)`` agent positions in the zone-test coordinates.
        points: ``(H, n)`` targets; intensity: ``(H,)``.
    """
    dist, _ = cKDTree(agents).query(points)
    return float((intensity * dist**2).sum() / len(points))


def lloyd(
    points: np.ndarray, intensity: np.ndarray, start: np.ndarray, iterations: int = 300, tol_m: float = 1e-9
) -> tuple[np.ndarray, float, int]:
    """Discrete Lloyd (Voronoi centroid) iteration on a target set, the centralized baseline.

    Every iteration assigns each target to its nearest agent and moves every agent that owns a
    target to the intensity-weighted centroid of its cell.

    Args:
        points: ``(H, n)``; intensity: ``(H,)``; start: ``(N, n)`` initial agent positions.

    Returns:
        Final ``(N, n)`` positions, their locational cost, and the iterations run.
    """
    agents = np.array(start, dtype=float)
    n_agents, dim = agents.shape
    done = 0
    for it in range(1, iterations + 1):
        done = it
        _, owner = cKDTree(agents).query(points)
        mass = np.bincount(owner, weights=intensity, minlength=n_agents)
        moved = agents.copy()
        has = mass > 0
        for axis in range(dim):
            moment = np.bincount(owner, weights=intensity * points[:, axis], minlength=n_agents)
            moved[has, axis] = moment[has] / mass[has]
        step = float(np.abs(moved - agents).max())
        agents = moved
        if step < tol_m:
            break
    return agents, locational_cost(agents, points, intensity), done


def weight_error(weights: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """``(T, N_F)`` largest ``|w_ij(t) - varpi_ij|`` of each follower, from ``(T, N_F, n+1)``."""
    return np.abs(weights - desired[None]).max(-1)
