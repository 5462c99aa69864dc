"""A dry run as a flight log: :class:`DryRunWriter` writes a dry run's ticks through a
:class:`gcs.recorder.FlightRecorder` (the live flight's own recorder), one by one, and
:func:`record_dry_run` writes a finished dry run (``gcs simulate --record``); ``gcs simulate
--foxglove`` streams through the same writer while the run is computed (:mod:`gcs.simstream`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from covernet.law import STATE_NAMES
from covernet.planning import Plan
from covernet.simulate import Flight
from covernet.targets import Targets
from fleet.codecs import AgentState, Coverage
from fleet.fleetfile import Fleet
from fleet.states import BridgeStatus, ZoneState
from gcs.recorder import FlightRecorder, dry_run_mission

if TYPE_CHECKING:
    from gcs.liveview import LiveView


class DryRunWriter:
    """Writes a dry run's ticks through a :class:`FlightRecorder`, one by one: what
    :func:`record_dry_run` does after the run, and what ``gcs simulate --foxglove`` does while
    the run is computed (``covernet.simulate.simulate``'s ``on_tick``).

    Call :meth:`start`, then :meth:`tick` for every control tick in order, then :meth:`end`.
    """

    def __init__(self, rec: FlightRecorder, fleet: Fleet, rate_hz: float) -> None:
        net = fleet.network
        self.rec = rec
        self.rate_hz = float(rate_hz)
        self._n = net.n_agents
        self._first = net.first_follower
        self._nbrs = [net.neighbours_of(a) for a in range(self._first, self._n + 1)]
        self._fleet = fleet
        self._last_pos: np.ndarray | None = None

    def start(self, plan: Plan, targets: Targets) -> None:
        """The mission in phase coverage (``coverage-start``) and the plan, at t = 0."""
        self.rec.mission(0, dry_run_mission(self._fleet))
        self.rec.plan(0, plan, targets)

    def tick(
        self,
        t_s: float,
        wall_unix_s: float,
        positions: np.ndarray,
        setpoints: np.ndarray,
        weights: np.ndarray,
        zone_counts: np.ndarray,
        zone_states: np.ndarray,
    ) -> None:
        """One control tick: every agent's state, every coverage report, a fleet snapshot.

        Args:
            t_s: simulated time, s.
            wall_unix_s: the wall clock the states carry.
            positions, setpoints: ``(N, 3)`` map frame, metres.
            weights: ``(N_F, n+1)`` in ``in_neighbours`` order; zone_counts, zone_states:
                ``(N_F,)``.
        """
        rec, n, first = self.rec, self._n, self._first
        t_ns = round(float(t_s) * 1e9)
        pos_arr = np.asarray(positions, dtype=float)
        vel_arr = (
            np.zeros_like(pos_arr) if self._last_pos is None else (pos_arr - self._last_pos) * self.rate_hz
        )
        self._last_pos = pos_arr.copy()
        pos, v, sp = pos_arr.tolist(), vel_arr.tolist(), np.asarray(setpoints).tolist()
        for i in range(n):
            rec.agent_state(
                t_ns,
                AgentState(
                    i + 1, 1, float(t_s), wall_unix_s, tuple(pos[i]), tuple(v[i]), BridgeStatus.ACTIVE
                ),
            )
        for i in range(first - 1):
            rec.coverage(
                t_ns, Coverage(i + 1, float(t_s), {}, 0, ZoneState.LEADER, tuple(sp[i]), BridgeStatus.ACTIVE)
            )
        w = np.asarray(weights).tolist()
        counts = np.asarray(zone_counts).tolist()
        states = np.asarray(zone_states).tolist()
        for row, ids in enumerate(self._nbrs):
            rec.coverage(
                t_ns,
                Coverage(
                    first + row,
                    float(t_s),
                    dict(zip(ids, w[row], strict=True)),
                    int(counts[row]),
                    STATE_NAMES.get(int(states[row]), "ok"),
                    tuple(sp[first - 1 + row]),
                    BridgeStatus.ACTIVE,
                ),
            )
        rec.fleet_snapshot(t_ns, pos_arr, np.asarray(setpoints, dtype=float))

    def end(self, t_s: float, wall_s: float) -> None:
        """The ``flight-end`` event at ``t_s`` (simulated s), the run having taken ``wall_s``."""
        self.rec.event(
            round(float(t_s) * 1e9), "flight-end", f"dry run: {t_s:.2f} s of flight in {wall_s:.3f} s"
        )


def record_dry_run(
    path: str | Path | None,
    fleet: Fleet,
    plan: Plan,
    targets: Targets,
    flight: Flight,
    started_unix_s: float | None = None,
    live: LiveView | None = None,
    speed: float | None = None,
) -> dict[str, Any]:
    """Write a dry run (:func:`covernet.simulate.simulate`) as a flight log, through the same
    recorder as a live flight (:class:`DryRunWriter`): the mission in phase coverage and
    ``coverage-start`` at t = 0, the plan and targets, every tick's agent states and coverage
    messages, fleet snapshots, and an end event. Velocities are the backward differences of the
    positions (0 at the start); the wall clock of a tick is its share of the run's wall time
    from ``started_unix_s``.

    With ``live``, the same messages go to the live view too; with ``speed`` (simulated seconds
    per wall second) the ticks are paced so a viewer watches the flight at that speed. ``path``
    None: the live view only.

    Returns:
        The recorder's :meth:`FlightRecorder.stats` after closing.
    """
    t_s = flight.t_s
    ticks = len(t_s)
    rate_hz = 1.0 / float(t_s[1] - t_s[0]) if ticks > 1 else fleet.mission.setpoint_rate_hz
    started = time.time() - flight.wall_s if started_unix_s is None else started_unix_s
    paced_from = time.monotonic()
    with FlightRecorder(path, fleet, source="simulate", flush_interval_s=0, live=live) as rec:
        out = DryRunWriter(rec, fleet, rate_hz)
        out.start(plan, targets)
        for k in range(ticks):
            if speed is not None:
                ahead_s = (float(t_s[k]) - float(t_s[0])) / speed - (time.monotonic() - paced_from)
                if ahead_s > 0:
                    time.sleep(ahead_s)
            wall = started + flight.wall_s * (k / max(1, ticks - 1))
            out.tick(
                float(t_s[k]),
                wall,
                flight.positions[k],
                flight.setpoints[k],
                flight.weights[k],
                flight.zone_counts[k],
                flight.zone_state[k],
            )
        out.end(float(t_s[-1]) if ticks else 0.0, flight.wall_s)
    return rec.stats()
