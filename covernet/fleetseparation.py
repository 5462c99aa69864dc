"""The separation of the whole fleet at once, for the dry run: what :func:`separate_one` does on
each vehicle, with the common case (the law's setpoint already inside the agent's cell, no
standing vehicle across its way) decided for every agent in one pass of array arithmetic. Only
the agents it cannot clear with room to spare are handed to :func:`separate_one`, so the result
is the per-agent one bit for bit.
"""

from __future__ import annotations

import numpy as np

from covernet.separation import (
    SeparationParams,
    own_reach_m,
    reported_pairs,
    separate_one,
    stop_room_m,
    way_is_clear,
)


def limit_speed_fleet(setpoints_m: np.ndarray, pos_m: np.ndarray, params: SeparationParams) -> np.ndarray:
    """:func:`covernet.separation.limit_speed` of every agent: ``(N, 3)`` setpoints moved
    towards ``pos_m`` ``(N, 3)`` until within the braking distance of the speed cap."""
    out = np.array(setpoints_m, dtype=float)
    reach_m = params.speed_cap_m_s**2 / (2.0 * params.brake_m_s2)
    step = out[:, :2] - pos_m[:, :2]
    length = np.hypot(step[:, 0], step[:, 1])
    far = length > reach_m
    out[far, :2] = pos_m[far, :2] + step[far] * (reach_m / length[far])[:, None]
    return out


def separate_fleet(
    setpoints_m: np.ndarray, pos_m: np.ndarray, vel_m_s: np.ndarray, params: SeparationParams
) -> np.ndarray:
    """Every agent's corrected setpoint, each from the vehicles its sensor reports (those within
    :func:`covernet.separation.report_radius_m` at the two speeds).

    Args:
        setpoints_m, pos_m, vel_m_s: ``(N, 3)`` map frame, metres and m/s.

    Returns:
        ``(N, 3)`` setpoints, equal to :func:`separate_one` of each agent.
    """
    out = limit_speed_fleet(setpoints_m, pos_m, params)
    a, b = reported_pairs(pos_m, vel_m_s, params)
    if len(a) == 0:
        return out
    # both directions of every pair: agent ``me`` sees vehicle ``other``
    me, other = np.concatenate([a, b]), np.concatenate([b, a])
    hard = _needs_one_by_one(out, pos_m, vel_m_s, me, other, params)
    if hard.any():
        near: dict[int, list[int]] = {}
        for i, j in zip(a.tolist(), b.tolist(), strict=True):
            near.setdefault(i, []).append(j)
            near.setdefault(j, []).append(i)
        for i in np.flatnonzero(hard).tolist():
            js = near[i]
            out[i] = separate_one(setpoints_m[i], pos_m[i], vel_m_s[i], pos_m[js], params, False, vel_m_s[js])
    seen = np.zeros(len(out), dtype=bool)
    seen[me] = True
    easy = seen & ~hard
    # what separate_one gives an agent whose way is clear: its position plus the step
    out[easy, :2] = pos_m[easy, :2] + (out[easy, :2] - pos_m[easy, :2])
    return out


def _needs_one_by_one(
    out_m: np.ndarray,
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    me: np.ndarray,
    other: np.ndarray,
    params: SeparationParams,
) -> np.ndarray:
    """``(N,)``: the agents whose speed-limited setpoint ``out_m`` may be corrected (outside a
    face of the cell, or a standing vehicle near the straight way to it): see :func:`way_is_clear`."""
    n = len(pos_m)
    rel = pos_m[me, :2] - pos_m[other, :2]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    hard = np.zeros(n, dtype=bool)
    away = rel / np.maximum(dist, 1e-6)[:, None]
    vel = vel_m_s[:, :2]
    own_vel = vel[me]
    speed = np.hypot(vel[:, 0], vel[:, 1])
    own_reach = own_reach_m(params, -(away[:, 0] * own_vel[:, 0] + away[:, 1] * own_vel[:, 1]), speed[me])
    their_vel = vel[other]
    their_reach = stop_room_m(params, np.maximum((their_vel * away).sum(axis=1), 0.0))
    half_gap = (dist - params.rest_m) / 2.0
    limit = np.maximum(half_gap - (own_reach + their_reach) / 2.0, np.minimum(half_gap, 0.0))
    goal = out_m[me, :2] - pos_m[me, :2]
    clear = way_is_clear(goal, away, limit, rel, speed[other], dist, params)
    hard[me[~clear]] = True
    return hard
