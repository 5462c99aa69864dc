"""Ground contact and unpowered flight, shared by both fleet models: ``z >= 0``; a vehicle
pressed onto the ground stops sinking and, unless pushed sideways harder than friction holds,
stops sliding; a disarmed vehicle falls under gravity with linear drag. Vectors are ``(3, N)``,
map frame, SI units.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.airframe import GRAVITY_M_S2
from sitl.vecmath import E3


def free_fall(
    pos_m: np.ndarray, vel_m_s: np.ndarray, dt_s: float, drag_per_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact step of ``r'' = -g e3 - c r'``: new position and velocity, ``(3, k)`` each."""
    gravity = -GRAVITY_M_S2 * E3
    if drag_per_s == 0.0:
        return pos_m + vel_m_s * dt_s + 0.5 * gravity * dt_s**2, vel_m_s + gravity * dt_s
    decay = math.exp(-drag_per_s * dt_s)
    terminal = gravity / drag_per_s
    new_pos = pos_m + terminal * dt_s + (vel_m_s - terminal) * ((1.0 - decay) / drag_per_s)
    return new_pos, terminal + (vel_m_s - terminal) * decay


def open_loop_accel(vel_m_s: np.ndarray, drag_per_s: float) -> np.ndarray:
    """``(3, N)`` acceleration of a disarmed vehicle, m/s^2."""
    return -GRAVITY_M_S2 * E3 - drag_per_s * vel_m_s


def ground_contact(
    z_m: np.ndarray, accel_free_m_s2: np.ndarray, friction: float
) -> tuple[np.ndarray, np.ndarray]:
    """Which vehicles the ground presses, and which of those it also holds: ``(N,)`` bool each.

    Args:
        z_m: ``(N,)`` heights.
        accel_free_m_s2: ``(3, N)`` acceleration without the ground's reaction.
        friction: the airframe's ground friction.
    """
    pressed = (z_m <= 0.0) & (accel_free_m_s2[2] <= 0.0)
    sideways = np.hypot(accel_free_m_s2[0], accel_free_m_s2[1])
    return pressed, pressed & (sideways <= -friction * accel_free_m_s2[2])


def ground_reaction(vec: np.ndarray, pressed: np.ndarray, held: np.ndarray) -> np.ndarray:
    """``(3, N)`` acceleration or jerk with the ground's reaction: no sinking, no sliding."""
    out = vec.copy()
    out[2, pressed] = 0.0
    out[:2, held] = 0.0
    return out


def land(
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    accel_free_m_s2: np.ndarray,
    friction: float,
    start_pos_m: np.ndarray,
) -> np.ndarray:
    """Apply ground contact in place to ``(3, N)`` positions and velocities after a step.

    Args:
        pos_m, vel_m_s: the step's result, changed in place.
        accel_free_m_s2: ``(3, N)`` acceleration without the ground's reaction.
        friction: the airframe's ground friction.
        start_pos_m: ``(3, N)`` positions before the step.

    Returns:
        ``(N,)`` bool, the vehicles the ground holds (the caller sets them level).
    """
    below = pos_m[2] <= 0.0
    pos_m[2, below] = 0.0
    vel_m_s[2, below] = np.maximum(vel_m_s[2, below], 0.0)
    pressed, held = ground_contact(pos_m[2], accel_free_m_s2, friction)
    vel_m_s[2, pressed] = 0.0
    vel_m_s[:2, held] = 0.0
    # a vehicle held through the whole step has not crept within it either
    stayed = held & (start_pos_m[2] <= 0.0)
    pos_m[:2, stayed] = start_pos_m[:2, stayed]
    return held
