"""The fleet's bring-up: its stages (probe, links and bridges, GUIDED, arm, takeoff, coverage
start), each stage's check of the vehicles still late, the commands resent to them, and each
stage's timeout.

A :class:`BringUp` belongs to a :class:`~gcs.daemon.GroundStation`: it reads the station's
vehicle views and bridge states, and sets its mission phase, events and coverage start.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from fleet.ids import ids_text
from fleet.states import (
    COVERING_STATUSES,
    FLYING_STATUSES,
    BridgeStatus,
    BringupStage,
    CopterMode,
    MissionPhase,
)
from gcs.mission import mission_for
from gcs.vehicles import TAKEOFF, M

if TYPE_CHECKING:
    from gcs.daemon import GroundStation


@dataclass(frozen=True)
class Stage:
    """One bring-up stage: its name and how long it may take, seconds (wall or simulated, see
    :meth:`BringUp.limit_s`)."""

    name: BringupStage
    timeout_s: float


STAGES = (
    Stage(BringupStage.PROBE, 3.0),
    Stage(BringupStage.LINKS, 120.0),
    Stage(BringupStage.GUIDED, 20.0),
    Stage(BringupStage.ARM, 20.0),
    Stage(BringupStage.TAKEOFF, 60.0),
    Stage(BringupStage.COVERAGE, 20.0),
)


class BringUp:
    """Where the bring-up is: the current stage, since when, and why it failed if it did.

    Args:
        gs: the ground station whose fleet this brings up.
    """

    def __init__(self, gs: GroundStation) -> None:
        self.gs = gs
        #: index of the current stage in STAGES; len(STAGES) once the fleet flies
        self.index = 0
        #: each bring-up stage's check: the vehicles still late (None: not over yet)
        self._late_in: dict[BringupStage, Callable[[float, Stage], list[int] | None]] = {
            BringupStage.PROBE: self._late_probe,
            BringupStage.LINKS: self._late_links,
            BringupStage.GUIDED: self._late_guided,
            BringupStage.ARM: self._late_arm,
            BringupStage.TAKEOFF: self._late_takeoff,
            BringupStage.COVERAGE: self._late_coverage,
        }
        #: when the current stage began, wall seconds (``time.time()``)
        self.started = time.time()
        #: why the bring-up stopped (a stage timed out, with the late vehicles), or None
        self.failed: str | None = None
        self._resent_at = -math.inf

    @property
    def done(self) -> bool:
        """Every stage is over: the fleet flies."""
        return self.index >= len(STAGES)

    # ------------------------------------------------------------------------ the stages

    def _late_probe(self, now: float, stage: Stage) -> list[int] | None:
        return [] if self._probe(now, stage) else None

    def _late_links(self, now: float, stage: Stage) -> list[int]:
        gs = self.gs
        views = gs.vehicles.views
        late = [v.agent_id for v in views if not v.alive(now) or v.pos_m is None]
        return late + [a for a in range(1, len(views) + 1) if a not in gs.alive_bridges or a not in gs.states]

    def _late_guided(self, now: float, stage: Stage) -> list[int]:
        vehicles = self.gs.vehicles
        late = [v.agent_id for v in vehicles.views if v.mode != CopterMode.GUIDED]
        self._resend(late, lambda k: vehicles.set_mode(k, CopterMode.GUIDED), now)
        return late

    def _late_arm(self, now: float, stage: Stage) -> list[int]:
        vehicles = self.gs.vehicles
        late = [v.agent_id for v in vehicles.views if not v.armed]
        self._resend(late, vehicles.arm, now)
        return late

    def _late_takeoff(self, now: float, stage: Stage) -> list[int]:
        vehicles = self.gs.vehicles
        views, alt = vehicles.views, self.gs.fleet.mission.altitude_m
        late = [v.agent_id for v in views if v.pos_m is None or abs(v.pos_m[2] - alt) > 0.3]
        # not landed_state alone: it flickers while motors spool on the ground
        climbing = {
            v.agent_id
            for v in views
            if v.acks.get(M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_ACCEPTED
            or v.landed_state == TAKEOFF
            or (v.pos_m is not None and v.pos_m[2] > 0.5)
        }
        self._resend([a for a in late if a not in climbing], lambda k: vehicles.takeoff(k, alt), now)
        return late

    def _late_coverage(self, now: float, stage: Stage) -> list[int]:
        gs = self.gs
        gs.set_phase(MissionPhase.COVERAGE, "fleet at mission altitude")
        if gs.coverage_start_sim_s is None:
            gs.coverage_start_sim_s = gs.sim_time_s()
        return [
            a
            for a in range(1, len(gs.vehicles.views) + 1)
            if gs.states.get(a) is None or gs.states[a].status != BridgeStatus.ACTIVE
        ]

    # ------------------------------------------------------------------------ progress

    def advance(self, now: float) -> None:
        """Check the current stage at wall time ``now`` (seconds): on to the next one when no
        vehicle is late, failed when it is late past the stage's limit."""
        stage = STAGES[self.index]
        late = self._late_in[stage.name](now, stage)
        if late is None:
            return
        if not late:
            self.gs.event("stage", self.done_text(stage.name, now - self.started))
            self.index += 1
            self.started = now
            self._resent_at = -math.inf
            return
        limit_s = self.limit_s(stage)
        if now - self.started > limit_s:
            self.failed = f"stage {stage.name} timed out after {limit_s:.0f} s; late: {ids_text(late)}"
            self.gs.event("stage", self.failed)

    def done_text(self, name: str, took_s: float) -> str:
        """The operator's one line for a stage done, e.g. ``arm: 57/57 in 1.0 s``."""
        gs = self.gs
        n = len(gs.vehicles.views)
        if name == BringupStage.PROBE:
            return f"probe: no fleet flying yet, bringing {n} vehicles up ({took_s:.1f} s)"
        if name == BringupStage.TAKEOFF:
            return f"takeoff: {n}/{n} at {gs.fleet.mission.altitude_m:g} m in {took_s:.1f} s"
        if name == BringupStage.COVERAGE:
            return f"coverage: {n}/{n} bridges active in {took_s:.1f} s"
        return f"{name}: {n}/{n} in {took_s:.1f} s"

    def limit_s(self, stage: Stage) -> float:
        """A stage's timeout in wall seconds: the vehicles' stages (GUIDED, arming, takeoff,
        coverage start) take simulated time, so a fleet simulated slower than real time gets
        proportionally longer; starting processes and links is wall time."""
        if stage.name in (BringupStage.PROBE, BringupStage.LINKS):
            return stage.timeout_s
        return stage.timeout_s / min(self.gs.time_scale, 1.0)

    def _probe(self, now: float, stage: Stage) -> bool:
        """Is the fleet already flying a mission (a restarted gcs)? Bridges that have one
        publish their states; then this gcs takes the fleet over where it is, with a newer
        mission version, instead of bringing it up again. Returns True when the probe is over."""
        gs = self.gs
        flying = [s for s in gs.states.values() if s.version >= 1 and s.status in FLYING_STATUSES]
        if not flying and now - self.started < stage.timeout_s:
            return False
        if flying and len(flying) < len(gs.vehicles.views) and now - self.started < 1.5:
            return False  # a moment more to hear every bridge
        if flying:
            version = max(s.version for s in flying) + 1
            phase = (
                MissionPhase.COVERAGE
                if any(s.status in COVERING_STATUSES for s in flying)
                else MissionPhase.HOLD
            )
            gs.mission = mission_for(gs.fleet, version, phase, gs.time_scale)
            gs.event(
                "probe",
                f"fleet already flying mission v{version - 1} ({len(flying)} bridges): taking it over as v{version}",
            )
            gs.publish_mission()
            self.index = len(STAGES)  # flying already: no GUIDED, arm or takeoff again
            self.started = now
            gs.coverage_start_sim_s = gs.sim_time_s()
            return False
        gs.publish_mission()
        return True

    def _resend(self, late: list[int], send: Callable[[int], None], now: float) -> None:
        """``send(k)`` to each late agent's link index, at most once a wall second."""
        if now - self._resent_at < 1.0:
            return
        self._resent_at = now
        for agent in late:
            send(agent - 1)
