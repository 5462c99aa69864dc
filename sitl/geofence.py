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


def inside_fence(params: ParamTable, vehicle: int, pos: np.ndarray) -> np.ndarray:
    """The ``(3,)`` position ``pos`` pulled FENCE_MARGIN inside the vehicle's enabled fences."""
    margin = params.value(vehicle, "FENCE_MARGIN")
    out = pos.copy()
    if fence_on(params, vehicle, 1):
        out[2] = min(out[2], params.value(vehicle, "FENCE_ALT_MAX") - margin)
    if fence_on(params, vehicle, 2):
        limit = params.value(vehicle, "FENCE_RADIUS") - margin
        dist = math.hypot(out[0], out[1])
        if dist > limit:
            out[:2] *= limit / dist
    return out


def breaches(params: ParamTable, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which of the ``(N, 3)`` positions are above the altitude fence and which outside the
    circle, where that fence is enabled: ``(N,)`` bool each."""
    p = params
    enabled = p["FENCE_ENABLE"] > 0
    ftype = p["FENCE_TYPE"].astype(np.int64)
    alt_out = enabled & ((ftype & 1) != 0) & (pos[:, 2] > p["FENCE_ALT_MAX"])
    circle_out = enabled & ((ftype & 2) != 0) & (np.hypot(pos[:, 0], pos[:, 1]) > p["FENCE_RADIUS"])
    return alt_out, circle_out
