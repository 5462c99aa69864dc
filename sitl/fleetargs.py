"""Checking and laying out the fleet steppers' arguments: the step, the per-vehicle commands,
the gains and the vehicles a reset places; public arrays are one row per vehicle, ``(N, 3)`` or
``(N,)``, and come back component-major, ``(3, N)``.
"""

from __future__ import annotations

import math

import numpy as np

from covernet.gains import check_hurwitz
from sitl.vecmath import wrap_rad


def as_rows(value, n: int, width: int | None, name: str) -> np.ndarray:
    """``value`` as a float array of shape ``(n, width)`` (or ``(n,)``), broadcasting allowed."""
    shape = (n,) if width is None else (n, width)
    try:
        return np.broadcast_to(np.asarray(value, dtype=float), shape)
    except ValueError:
        raise ValueError(f"{name} must broadcast to shape {shape}, got {np.shape(value)}") from None


def gain_rows(gains_k, n: int) -> np.ndarray:
    """``(n, 4)`` Hurwitz-checked gain rows ``k1..k4``."""
    k = np.array(as_rows(gains_k, n, 4, "gains_k"))
    for row in np.unique(k, axis=0):
        check_hurwitz(row)
    return k


def as_indices(index, n: int) -> np.ndarray:
    """Vehicle index, index array, slice or ``(N,)`` bool mask as a 1-D index array."""
    return np.atleast_1d(np.arange(n)[index])


def check_dt(dt_s: float) -> float:
    """The step ``dt_s`` as a float, seconds; ValueError unless positive and finite."""
    dt_s = float(dt_s)
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ValueError(f"dt_s must be a positive number of seconds, got {dt_s}")
    return dt_s


def step_commands(
    n: int, setpoint_pos_m, setpoint_vel_m_s, yaw_setpoint_rad, active
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A step's arguments checked and laid out: ``(3, N)``, ``(3, N)``, ``(N,)``, ``(N,)`` bool."""
    return (
        as_rows(setpoint_pos_m, n, 3, "setpoint_pos_m").T,
        as_rows(setpoint_vel_m_s, n, 3, "setpoint_vel_m_s").T,
        as_rows(yaw_setpoint_rad, n, None, "yaw_setpoint_rad"),
        np.broadcast_to(np.asarray(active, dtype=bool), (n,)),
    )


def spawn(index, n: int, pos_m, yaw_rad) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For reset: indices ``(k,)``, positions ``(3, k)`` not below ground, yaw ``(k,)`` and
    ``(k,)`` bool airborne."""
    idx = as_indices(index, n)
    pos = np.array(np.broadcast_to(np.asarray(pos_m, dtype=float), (idx.size, 3))).T
    pos[2] = np.maximum(pos[2], 0.0)
    yaw = wrap_rad(np.array(np.broadcast_to(np.asarray(yaw_rad, dtype=float), (idx.size,))))
    return idx, pos, yaw, pos[2] > 0.0
