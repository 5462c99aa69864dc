"""The geofence of every vehicle, from its FENCE_* parameters: a maximum altitude (FENCE_TYPE
bit 1) and a circle around home (bit 2). Positions are in the map frame, metres, home at the
origin.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.params import ParamTable


def fence_on(params: ParamTable, vehicle: int, bit: int) -> bool:
    """Whether the vehicle's fence is enabled with the FENCE_TYPE ``bit`` (1 altitude, 2 circle)."""
    p = params
    return p.value(vehicle, "FENCE_ENABLE") != 0 and (int(p.value(vehicle, "FENCE_TYPE")) & bit) != 0


def inside_fence(params: ParamTable, vehicle: int, pos) -> tuple[float, float, float]:
    """The position ``pos`` (3 floats, map frame, m) pulled FENCE_MARGIN inside the vehicle's
    enabled fences, as plain floats (one target message at a time)."""
    x, y, z = (float(c) for c in pos)
    values = params.values
    if values["FENCE_ENABLE"][vehicle] == 0:
        return x, y, z
    fence_type = int(values["FENCE_TYPE"][vehicle])
    margin = float(values["FENCE_MARGIN"][vehicle])
    if fence_type & 1:
        z = min(z, float(values["FENCE_ALT_MAX"][vehicle]) - margin)
    if fence_type & 2:
        limit = float(values["FENCE_RADIUS"][vehicle]) - margin
        dist = math.hypot(x, y)
        if dist > limit:
            scale = limit / dist
            x, y = x * scale, y * scale
    return x, y, z


def breaches(params: ParamTable, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which of the ``(N, 3)`` positions are above the altitude fence and which outside the
    circle, where that fence is enabled: ``(N,)`` bool each."""
    p = params
    enabled = p["FENCE_ENABLE"] > 0
    ftype = p["FENCE_TYPE"].astype(np.int64)
    alt_out = enabled & ((ftype & 1) != 0) & (pos[:, 2] > p["FENCE_ALT_MAX"])
    circle_out = enabled & ((ftype & 2) != 0) & (np.hypot(pos[:, 0], pos[:, 1]) > p["FENCE_RADIUS"])
    return alt_out, circle_out
