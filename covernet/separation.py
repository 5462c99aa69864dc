"""Separation between vehicles: a correction of each agent's setpoint that keeps every pair
apart in the horizontal plane while the fleet flies the coverage law.

The paper's law steers each follower to a convex combination of its in-neighbours and says
nothing about the other agents: in transit from a take-off grid two agents of different zones
came within 0.2 m of each other in the dry run. This layer needs only what an onboard
proximity sensor (ADS-B In, Remote ID, a detect-and-avoid radar) reports: the positions and
velocities of the vehicles within a few metres. For every vehicle ``j`` near agent ``i``,
with ``u`` the horizontal unit vector from ``j`` to ``i``, ``d`` their distance and ``c`` their
closing speed, the setpoint is moved so that its offset from the vehicle points away from
``j`` by at least ``gain * (d_act - d)`` along ``u``, where ``d_act = min_m + margin_m +
horizon_s * c + c**2 / (2 * brake_m_s2)`` (for ``c > 0``) grows with the closing speed: the
distance the two cover before the correction acts, plus what they need to brake at the
autopilot's acceleration limit (ArduCopter's WPNAV_ACCEL, 2.5 m/s² by default). The
component across ``u`` is kept, so two agents slide past each other instead of stopping;
with both doing it the correction is reciprocal. Far from everyone the setpoint is the law's,
so the plan's convergence is untouched wherever the desired positions are at least
``min_m + margin_m`` apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

#: The farthest a setpoint is sent away from one vehicle, metres. Unbounded, the pushes in a
#: crowd feed on themselves (a bigger push, a faster vehicle, a larger acting distance, a
#: bigger push...): a dense 489-agent fleet ran away in the dry run.
MAX_AWAY_M = 4.0


@dataclass(frozen=True)
class SeparationParams:
    """Attributes:
    min_m: the separation to keep, metres (horizontal).
    margin_m: kept beyond ``min_m`` at rest.
    horizon_s: how far ahead closing speeds count, seconds.
    gain: how hard the setpoint is pushed away per metre inside ``d_act``.
    brake_m_s2: the deceleration the vehicle can count on (the autopilot's limit).
    sense_m: the proximity sensor's range (vehicles farther away are not reported).
    """

    min_m: float = 1.0
    margin_m: float = 0.2
    horizon_s: float = 0.7
    gain: float = 1.0
    brake_m_s2: float = 2.5
    sense_m: float = 8.0

    def __post_init__(self) -> None:
        if not (
            self.min_m > 0
            and self.margin_m >= 0
            and self.horizon_s >= 0
            and self.gain > 0
            and self.brake_m_s2 > 0
        ):
            raise ValueError(
                "separation: min_m, gain and brake_m_s2 must be > 0, margin_m and horizon_s >= 0"
            )
        if self.sense_m <= self.min_m + self.margin_m:
            raise ValueError("separation: sense_m must exceed min_m + margin_m")


def separate_one(
    setpoint_m: np.ndarray,
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    others_pos_m: np.ndarray,
    others_vel_m_s: np.ndarray,
    params: SeparationParams,
) -> np.ndarray:
    """One agent's corrected setpoint.

    Args:
        setpoint_m: ``(3,)`` the law's setpoint, map frame.
        pos_m, vel_m_s: ``(3,)`` the agent's position and velocity.
        others_pos_m, others_vel_m_s: ``(M, 3)`` the vehicles its sensor reports (any within
            ``sense_m``; farther ones are ignored).

    Returns:
        ``(3,)`` the setpoint to send (the law's when nobody is near); altitude unchanged.
    """
    out = np.array(setpoint_m, dtype=float)
    if len(others_pos_m) == 0:
        return out
    offset = out[:2] - pos_m[:2]
    rel = pos_m[None, :2] - np.asarray(others_pos_m, dtype=float)[:, :2]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    rel_vel = vel_m_s[None, :2] - np.asarray(others_vel_m_s, dtype=float)[:, :2]
    for k in np.argsort(dist):
        d = dist[k]
        if d > params.sense_m:
            break
        u = rel[k] / d if d > 1e-6 else np.array([1.0, 0.0])
        closing = -float(rel_vel[k] @ u)
        closing = max(closing, 0.0)
        act = (
            params.min_m
            + params.margin_m
            + closing * (params.horizon_s + closing / (2.0 * params.brake_m_s2))
        )
        if d >= act:
            continue
        want = min(params.gain * (act - d), MAX_AWAY_M)
        along = float(offset @ u)
        if along < want:
            offset = offset + (want - along) * u
    out[:2] = pos_m[:2] + offset
    return out


def separate_fleet(
    setpoints_m: np.ndarray, pos_m: np.ndarray, vel_m_s: np.ndarray, params: SeparationParams
) -> np.ndarray:
    """Every agent's corrected setpoint, each from the vehicles within its sensor's range
    (what :func:`separate_one` does on each vehicle, for the dry run).

    Args:
        setpoints_m, pos_m, vel_m_s: ``(N, 3)``.

    Returns:
        ``(N, 3)`` setpoints.
    """
    out = np.array(setpoints_m, dtype=float)
    tree = cKDTree(pos_m[:, :2])
    pairs = tree.query_pairs(params.sense_m, output_type="ndarray")
    if len(pairs) == 0:
        return out
    near: dict[int, list[int]] = {}
    for a, b in pairs:
        near.setdefault(int(a), []).append(int(b))
        near.setdefault(int(b), []).append(int(a))
    for i, js in near.items():
        out[i] = separate_one(setpoints_m[i], pos_m[i], vel_m_s[i], pos_m[js], vel_m_s[js], params)
    return out
