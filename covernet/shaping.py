"""How an ArduCopter-style position controller shapes a guided position target.

The autopilot never hands a far target to its tracking law: it moves an intermediate setpoint
towards the target with a square-root controller, at most ``speed_xy`` horizontally,
``speed_up`` / ``speed_dn`` vertically and ``accel`` in all (ArduCopter's WPNAV_SPEED,
WPNAV_SPEED_UP, WPNAV_SPEED_DN and WPNAV_ACCEL), and the law tracks that setpoint with its
velocity as feed-forward. The sitl's vehicles do it at their physics rate, and the dry run flies
the same shaping, so that both brake as the separation assumes (at ``accel``) and neither flies
faster than its proximity sensor's range allows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The square-root controller's gain (1/s) near the target, and the share of the acceleration
#: limit its braking curve plans with (the rest absorbs the velocity slew's lag).
SHAPE_GAIN = 2.0
SHAPE_MARGIN = 0.7


@dataclass(frozen=True)
class ShapeLimits:
    """The shaping limits, m/s and m/s²: WPNAV_SPEED, WPNAV_SPEED_UP, WPNAV_SPEED_DN and
    WPNAV_ACCEL, ArduCopter's defaults but for the acceleration (ArduCopter's 2.5 m/s²)."""

    speed_xy_m_s: float = 10.0
    speed_up_m_s: float = 2.5
    speed_dn_m_s: float = 1.5
    accel_m_s2: float = 5.0


#: The sitl's vehicles' limits (its WPNAV_* defaults, sitl/params.py), which the dry run flies.
VEHICLE = ShapeLimits()


def sqrt_controller(error: np.ndarray, gain: float, accel: np.ndarray) -> np.ndarray:
    """ArduPilot's square-root controller: ``gain * error`` near the target, the braking curve
    ``sqrt(2 accel (error - accel / (2 gain^2)))`` further out; ``error`` >= 0."""
    knee = accel / gain**2
    return np.where(error <= knee, gain * error, np.sqrt(np.maximum(2.0 * accel * (error - knee / 2.0), 0.0)))


def shape(
    setpoint_m: np.ndarray,
    setpoint_vel_m_s: np.ndarray,
    target_m: np.ndarray,
    feed_vel_m_s: np.ndarray,
    dt_s: float,
    speed_xy_m_s: np.ndarray | float,
    speed_up_m_s: np.ndarray | float,
    speed_dn_m_s: np.ndarray | float,
    accel_m_s2: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of the shaped setpoint towards its target.

    Args:
        setpoint_m, setpoint_vel_m_s: ``(N, 3)`` the shaped setpoint and its velocity, map frame.
        target_m: ``(N, 3)`` the guided target.
        feed_vel_m_s: ``(N, 3)`` the target's own velocity (0 for a position target).
        dt_s: the step, seconds.
        speed_xy_m_s, speed_up_m_s, speed_dn_m_s, accel_m_s2: the limits, scalars or ``(N,)``;
            an acceleration <= 0 hands the raw target to the law.

    Returns:
        The new setpoint, its velocity and its acceleration, ``(N, 3)`` each.
    """
    n = len(setpoint_m)
    accel = np.broadcast_to(np.asarray(accel_m_s2, dtype=float), (n,))
    raw = accel <= 0
    sp = np.asarray(setpoint_m, dtype=float)
    vel = np.asarray(setpoint_vel_m_s, dtype=float)
    err = target_m - sp
    a = np.where(raw, 1.0, accel)
    v_xy = np.broadcast_to(np.asarray(speed_xy_m_s, dtype=float), (n,))
    v_up = np.broadcast_to(np.asarray(speed_up_m_s, dtype=float), (n,))
    v_dn = np.broadcast_to(np.asarray(speed_dn_m_s, dtype=float), (n,))
    d_xy = np.hypot(err[:, 0], err[:, 1])
    want_xy = np.minimum(v_xy, sqrt_controller(d_xy, SHAPE_GAIN, SHAPE_MARGIN * a)) / np.where(
        d_xy > 0, d_xy, 1.0
    )
    want = np.empty_like(err)
    want[:, :2] = err[:, :2] * want_xy[:, None]
    want_z = np.sign(err[:, 2]) * sqrt_controller(np.abs(err[:, 2]), SHAPE_GAIN, SHAPE_MARGIN * a)
    want[:, 2] = np.clip(want_z, -v_dn, v_up)
    want += feed_vel_m_s
    change = want - vel
    norm = np.linalg.norm(change, axis=1)
    step = np.minimum(1.0, a * dt_s / np.where(norm > 0, norm, 1.0))
    acc = change * (step / dt_s)[:, None]
    vel = vel + acc * dt_s
    nxt = sp + vel * dt_s
    # arrive exactly: the last step lands on the target instead of overshooting it
    close = np.linalg.norm(err, axis=1) <= np.linalg.norm(vel, axis=1) * dt_s + 1e-9
    nxt[close] = target_m[close]
    vel[close] = feed_vel_m_s[close]
    acc[close | raw] = 0.0
    nxt[raw] = target_m[raw]
    vel[raw] = feed_vel_m_s[raw]
    return nxt, vel, acc
