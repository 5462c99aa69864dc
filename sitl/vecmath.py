"""Column-major vector arithmetic of the fleet steppers: every vector is ``(3, N)``, one
contiguous row per component, one column per vehicle; angles are radians, in the map frame
(x east, y north, z up; yaw from east, counter-clockwise).
"""

from __future__ import annotations

import math

import numpy as np

E3 = np.array([[0.0], [0.0], [1.0]])  # (3, 1): broadcasts against (3, N)
_TWO_PI = 2.0 * math.pi
TINY = 1e-12


def wrap_rad(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to ``[-pi, pi)``."""
    return angle - _TWO_PI * np.floor((angle + math.pi) / _TWO_PI)


def col_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise dot product of two ``(3, N)`` arrays: ``(N,)``."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def col_norm(a: np.ndarray) -> np.ndarray:
    """Column-wise Euclidean norm of a ``(3, N)`` array: ``(N,)``."""
    return np.sqrt(col_dot(a, a))


def rotate_yaw(vec: np.ndarray, cos_yaw: np.ndarray, sin_yaw: np.ndarray) -> np.ndarray:
    """``(3, N)`` vectors rotated about map z by the angles whose cosines and sines are given."""
    return np.array([cos_yaw * vec[0] - sin_yaw * vec[1], sin_yaw * vec[0] + cos_yaw * vec[1], vec[2]])


def roll_pitch(heading_axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch ``(N,)`` that point the thrust axis along the unit ``(3, N)`` axis given
    in the heading frame."""
    c = heading_axis
    return np.arcsin(np.clip(-c[1], -1.0, 1.0)), np.arctan2(c[0], c[2])


def unit_or_up(vec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(3, N)`` unit vectors along ``vec`` (straight up where it vanishes) and ``(N,)`` norms."""
    norm = col_norm(vec)
    has_direction = norm > 1e-9
    unit = np.where(has_direction, vec / np.where(has_direction, norm, 1.0), E3)
    return unit, norm


def cone_axis(axis: np.ndarray, cos_max: float) -> np.ndarray:
    """Unit ``(3, N)`` axes tilted no more than ``acos(cos_max)``, keeping their azimuth.

    An axis out of the cone with no horizontal part points down; it is set straight up.
    """
    h_norm = np.hypot(axis[0], axis[1])
    has_azimuth = h_norm > TINY
    scale = math.sqrt(1.0 - cos_max**2) / np.where(has_azimuth, h_norm, 1.0)
    cone = np.where(
        has_azimuth, np.array([axis[0] * scale, axis[1] * scale, np.full_like(scale, cos_max)]), E3
    )
    return np.where(axis[2] < cos_max, cone, axis)
