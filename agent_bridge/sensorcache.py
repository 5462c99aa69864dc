"""A sensor's zone answer as a follower's bridge keeps it: the zone it was asked for, the
targets it returned, and whether it still describes the follower's zone as that moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covernet import geometry
from fleet.codecs import ZoneQuery


@dataclass
class SensorCache:
    """A zone answer: the zone it was asked for, its margin, and the targets it returned."""

    zone: np.ndarray
    margin_m: float
    points: np.ndarray
    intensity: np.ndarray
    regenerated: bool
    #: the vehicle's simulated time when the answer came
    sim_time_s: float = 0.0
    wide_frame: tuple[np.ndarray, np.ndarray] | None = None
    #: a regenerated answer's targets in barycentric coordinates of its zone ``(L, n+1)``
    lattice: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not self.regenerated and self.margin_m > 0:
            self.wide_frame = geometry.frame_of(ZoneQuery(self.zone, self.margin_m).widened())
        frame = geometry.frame_of(self.zone) if self.regenerated else None
        if frame is not None:
            origin, inverse = frame
            tail = (self.points - origin) @ inverse.T
            self.lattice = np.column_stack([1.0 - tail.sum(axis=1), tail])

    def covers(self, zone: np.ndarray, tol_m: float) -> bool:
        """Whether this answer still describes ``zone`` ``(n+1, n)``: inside the widened zone
        it was asked for, or (for a regenerated answer, whose targets are the lattice of one
        zone) every vertex within ``tol_m`` of that zone's."""
        if self.regenerated or self.margin_m <= 0:
            return bool(np.abs(zone - self.zone).max() <= tol_m)
        if self.wide_frame is None:
            return False
        origin, inverse = self.wide_frame
        tail = (zone - origin) @ inverse.T
        return bool((tail >= 0).all() and (tail.sum(axis=1) <= 1).all())

    def moved_to(self, zone: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A regenerated answer's targets carried to ``zone`` ``(n+1, n)``: each at the same
        barycentric coordinates, so all stay strictly inside the zone (their intensities are
        those the sensor smoothed for the zone it was asked for). ``(L, n)``, ``(L,)``."""
        if self.lattice is None:
            return self.points, self.intensity
        return self.lattice @ np.asarray(zone, dtype=float), self.intensity
