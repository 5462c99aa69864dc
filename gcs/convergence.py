"""Convergence of the fleet in coverage: the snapshots of its positions and setpoints from
coverage start, the settle detector that says when it converged to the plan, and the flight's
metrics against the plan.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from covernet import metrics
from covernet.targets import Targets
from gcs import report

# its lines are the daemon's: the operator's log says gcs.daemon for all of the ground station
log = logging.getLogger("gcs.daemon")

#: Snapshots of the fleet's positions for the flight metrics, per simulated second.
SNAPSHOT_RATE_HZ = 20.0
#: Converged: every agent within this of its setpoint and of the plan, setpoints moving less
#: than SETTLE_SPEED for SETTLE_FOR_S.
SETTLE_ERROR_M = 0.1
SETTLE_SPEED_M_S = 0.05
SETTLE_FOR_S = 2.0


@dataclass
class FlightRecord:
    """Fleet snapshots over the flight (simulated time), for the metrics."""

    t_s: list[float] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    setpoints: list[np.ndarray] = field(default_factory=list)

    def add(self, t_s: float, pos: np.ndarray, setpoints: np.ndarray) -> None:
        self.t_s.append(t_s)
        self.positions.append(pos.copy())
        self.setpoints.append(setpoints.copy())


class Convergence:
    """The fleet's snapshots from coverage start and whether (and when) it converged.

    Args:
        event: ``event(kind, text)``, the ground station's event log (the converged and
            settled-off-plan notes go there).
    """

    def __init__(self, event: Callable[[str, str], None]) -> None:
        self.event = event
        self.record = FlightRecord()
        #: simulated seconds from coverage start to the settling that converged, or None
        self.converged_sim_s: float | None = None
        self._settled_since: float | None = None
        self._settled_off_plan = False

    def restart(self) -> None:
        """A new mission version: not converged to its plan yet."""
        self.converged_sim_s = None
        self._settled_since = None

    def add(
        self,
        sim_s: float,
        start_s: float,
        pos: np.ndarray,
        setpoints: np.ndarray,
        covering: bool,
        desired: np.ndarray,
    ) -> None:
        """One snapshot of the fleet, and the settle check on it.

        Args:
            sim_s: the snapshot's simulated time, s.
            start_s: when coverage started, simulated s.
            pos: the vehicles' positions, shape (n, 3), metres (NaN: unknown).
            setpoints: the bridges' setpoints, shape (n, 3), metres (NaN: unknown).
            covering: the mission's phase is coverage (settling counts only then).
            desired: the plan's positions, shape (n, 3), metres.
        """
        self.record.add(sim_s - start_s, pos, setpoints)
        if not covering or np.isnan(pos).any() or np.isnan(setpoints).any():
            self._settled_since = None
            return
        err = np.linalg.norm(pos - setpoints, axis=1).max()
        if len(self.record.setpoints) >= 2:
            moved = (
                np.linalg.norm(self.record.setpoints[-1] - self.record.setpoints[-2], axis=1).max()
                * SNAPSHOT_RATE_HZ
            )
        else:
            moved = math.inf
        if err < SETTLE_ERROR_M and moved < SETTLE_SPEED_M_S:
            if self._settled_since is None:
                self._settled_since = sim_s
            if self.converged_sim_s is None and sim_s - self._settled_since >= SETTLE_FOR_S:
                to_plan = np.linalg.norm(pos - desired, axis=1)
                worst = int(np.argmax(to_plan))
                settled_s = self._settled_since - start_s
                if to_plan[worst] <= SETTLE_ERROR_M:
                    self.converged_sim_s = settled_s
                    self.event(
                        "converged",
                        f"at {settled_s:.2f} s after coverage start; worst error to the plan {to_plan[worst]:.3f} m",
                    )
                elif not self._settled_off_plan:
                    # still, but not where the plan is: say so once, and keep watching
                    self._settled_off_plan = True
                    log.warning(
                        "settled %.2f s after coverage start but %.2f m from the plan (agent %d): not converged",
                        settled_s,
                        to_plan[worst],
                        worst + 1,
                    )
                    self.event(
                        "settled",
                        f"at {settled_s:.2f} s after coverage start, {to_plan[worst]:.2f} m from the plan "
                        f"(agent {worst + 1}): not converged",
                    )
        else:
            self._settled_since = None
            self._settled_off_plan = False

    def metrics(self, desired: np.ndarray, targets: Targets, dim: int, braking: dict | None) -> dict:
        """The flight against the plan, counted from coverage start ({} before it).

        Args:
            desired: the plan's positions, shape (n, 3), metres.
            targets: the world's targets (for the locational cost).
            dim: the mission's dimension (2 or 3): the coordinates the cost counts.
            braking: the vehicles' braking report (:func:`gcs.braking.braking_report`) or None.

        Returns:
            ``braking``, ``duration_s``, ``largest_view_gap_s``, ``converged_0p5_s``,
            ``converged_0p1_s``, ``settled_s`` (seconds), ``final_max_error_m``, the separation
            fields of :func:`gcs.report.separation_fields` (metres) and ``locational_cost``.
        """
        rec = self.record
        if not rec.t_s:
            return {}
        t = np.array(rec.t_s)
        pos = np.array(rec.positions)
        ok = ~np.isnan(pos).any(axis=(1, 2))
        t, pos = t[ok], pos[ok]
        err = metrics.max_error(pos, desired)
        final = pos[-1]
        return {
            "braking": braking,
            "duration_s": round(float(t[-1]), 3),
            # the longest the gcs's view of the whole fleet was missing (a starved gcs process,
            # lost links): the settle times below are only as precise as this
            "largest_view_gap_s": round(float(np.diff(t).max()) if len(t) > 1 else 0.0, 3),
            "converged_0p5_s": metrics.settle_time(t, err, 0.5),
            "converged_0p1_s": metrics.settle_time(t, err, 0.1),
            "settled_s": self.converged_sim_s,
            "final_max_error_m": round(float(err[-1]), 6),
            **report.separation_fields(t, pos, digits=6),
            "locational_cost": round(
                metrics.locational_cost(final[:, :dim], targets.positions[:, :dim], targets.intensity),
                6,
            ),
        }
