"""The live fleet table: the document a ground station answers ``gcs/status`` with (what
``gcs status`` prints), one row per vehicle with its link, mode, bridge and errors.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from fleet.codecs import AgentState
from fleet.states import mode_name
from gcs.bringup import STAGES

if TYPE_CHECKING:
    from gcs.daemon import GroundStation


def fleet_status(gs: GroundStation) -> dict:
    """The live fleet table of ``gs`` now.

    Returns:
        ``fleet``, ``mission_version``, ``phase``, ``stage`` (a bring-up stage or ``flying``),
        ``stage_failed``, ``braking``, ``sim_time_s``, ``coverage_time_s``, ``converged_s``
        (simulated seconds), ``rejected_payloads``, ``recorder`` (its stats or None),
        ``agents`` (one row per vehicle: positions and distances in metres, rates in Hz) and
        the last 20 ``events``.
    """
    now = time.time()
    stage = STAGES[gs.stage_index].name if gs.stage_index < len(STAGES) else "flying"
    rows = []
    for view in gs.vehicles.views:
        a = view.agent_id
        cov = gs.coverage.get(a)
        pos = view.pos_m
        desired = gs.plan.desired_positions[a - 1]
        sp = np.array(cov.setpoint_m) if cov is not None else None
        rows.append(
            {
                "id": a,
                "role": gs.fleet.network.role(a),
                "link": "ok" if view.alive(now) else "lost",
                "link_rate_hz": round(view.rate_hz(now), 1),
                "link_rejected": gs.vehicles.links[a - 1].link.stats.rejected,
                "mode": mode_name(view.mode),
                "armed": view.armed,
                "bridge": bridge_status(
                    gs.states.get(a),
                    a in gs.alive_bridges,
                    now,
                    gs.time_scale,
                    gs.mission.stale_after_s,
                ),
                "bridge_rejected": None if a not in gs.states else gs.states[a].rejected,
                "pos": None if pos is None else [round(float(c), 3) for c in pos],
                "to_setpoint_m": None
                if pos is None or sp is None
                else round(float(np.linalg.norm(pos - sp)), 3),
                "to_plan_m": None if pos is None else round(float(np.linalg.norm(pos - desired)), 3),
                "zone": None if cov is None else f"{cov.zone_state}:{cov.zone_count}",
                "battery_pct": view.battery_pct,
            }
        )
    return {
        "fleet": gs.fleet.name,
        "mission_version": gs.mission.version,
        "phase": gs.mission.phase,
        "stage": stage,
        "stage_failed": gs.stage_failed,
        "braking": gs.braking,
        "sim_time_s": round(gs.sim_time_s(), 3),
        "coverage_time_s": None
        if gs.coverage_start_sim_s is None
        else round(gs.sim_time_s() - gs.coverage_start_sim_s, 3),
        "converged_s": gs.converged_sim_s,
        "rejected_payloads": gs.rejected,
        "recorder": None if gs.recorder is None else gs.recorder.stats(),
        "agents": rows,
        "events": gs.events[-20:],
    }


def bridge_status(
    state: AgentState | None, alive: bool, now: float, time_scale: float, stale_after_s: float
) -> str:
    """What a bridge last said of itself, or ``gone`` (its liveliness token vanished),
    ``stale`` (no state for longer than the mission's stale time), ``absent`` (never seen).

    Args:
        state: the bridge's newest state, or None (none yet).
        alive: its liveliness token is there.
        now: wall time, s (``time.time()``).
        time_scale: simulated seconds per wall second.
        stale_after_s: the mission's stale time, simulated s.
    """
    if state is None:
        return "alive" if alive else "absent"
    if not alive:
        return "gone"
    if (now - state.wall_time_s) * time_scale > max(1.0, stale_after_s):
        return "stale"
    return state.status
