"""The ground-station daemon (``gcs run``): publishes the mission, brings the fleet up in
stages, supervises it, detects convergence, obeys operator commands and lands it on request.

One thread runs everything: a selector over the vehicles' MAVLink links and a wake pipe that
Zenoh's callbacks write to after queueing their samples.
"""

from __future__ import annotations

import collections
import json
import logging
import math
import os
import selectors
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import zenoh

from covernet import metrics
from covernet.planning import Plan
from covernet.targets import Targets
from fleet import keys
from fleet.codecs import AgentState, CodecError, Coverage, Mission
from fleet.fleetfile import MAX_FLEET_FILE_BYTES, Fleet
from fleet.ids import ids_text, parse_agent_id
from fleet.states import (
    COVERING_STATUSES,
    FLYING_STATUSES,
    BridgeStatus,
    BringupStage,
    CopterMode,
    MissionPhase,
    mode_name,
)
from gcs import report
from gcs.braking import ANSWER_WAIT_S, BRAKING_PARAM, braking_report, braking_warnings
from gcs.mission import mission_for, plan_for
from gcs.recorder import FlightRecorder
from gcs.vehicles import TAKEOFF, M, VehicleLinks

log = logging.getLogger(__name__)

#: Rest between the daemon's rounds, wall seconds (telemetry is read in batches).
BATCH_S = 0.01
#: Snapshots of the fleet's positions for the flight metrics, per simulated second.
SNAPSHOT_RATE_HZ = 20.0
#: Converged: every agent within this of its setpoint and of the plan, setpoints moving less
#: than SETTLE_SPEED for SETTLE_FOR_S.
SETTLE_ERROR_M = 0.1
SETTLE_SPEED_M_S = 0.05
SETTLE_FOR_S = 2.0
#: Samples the states' and coverage reports' ring channels keep between two rounds.
INBOX_RING = 8192


@dataclass(frozen=True)
class Stage:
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


class GroundStation:
    """The fleet's ground station.

    Args:
        fleet: the fleet file.
        session: a Zenoh client session.
        targets: the world's targets (for the plan the flight is judged against).
        time_scale: the sitl's speed factor (simulated seconds per wall second).
        bring_up: fly the fleet up (links, GUIDED, arm, takeoff, coverage); False picks up a
            fleet that is already flying (a restarted gcs) without re-arming it.
        recorder: the flight log (mission, plan and ground truth, states, coverage, every
            MAVLink message to and from the vehicles, events, fleet snapshots), or None.
    """

    def __init__(
        self,
        fleet: Fleet,
        session: zenoh.Session,
        targets: Targets,
        time_scale: float = 1.0,
        bring_up: bool = True,
        recorder: FlightRecorder | None = None,
    ) -> None:
        self.fleet = fleet
        self.session = session
        self.targets = targets
        self.time_scale = time_scale
        self.bring_up = bring_up
        self.recorder = recorder
        self._sim_now_s = 0.0
        self.plan: Plan = plan_for(fleet, targets)
        self.mission = self._mission(version=1, phase=MissionPhase.STANDBY)
        if recorder is not None:
            recorder.plan(0, self.plan, targets)
        self.vehicles = VehicleLinks(
            fleet,
            position_rate_hz=SNAPSHOT_RATE_HZ,
            tap=self._record_mavlink if recorder else None,
            time_scale=time_scale,
        )
        self.stop_event = threading.Event()
        self.inbox: collections.deque = collections.deque(maxlen=200_000)
        self.states: dict[int, AgentState] = {}
        self.coverage: dict[int, Coverage] = {}
        self.alive_bridges: set[int] = set()
        self.events: list[dict] = []
        self.rejected = 0
        self.stage_index = 0
        #: each bring-up stage's check: the vehicles still late (None: not over yet)
        self._late_in: dict[BringupStage, Callable[[float, Stage], list[int] | None]] = {
            BringupStage.PROBE: self._late_probe,
            BringupStage.LINKS: self._late_links,
            BringupStage.GUIDED: self._late_guided,
            BringupStage.ARM: self._late_arm,
            BringupStage.TAKEOFF: self._late_takeoff,
            BringupStage.COVERAGE: self._late_coverage,
        }
        self.stage_started = time.time()
        self.stage_failed: str | None = None
        self.coverage_start_sim_s: float | None = None
        self.converged_sim_s: float | None = None
        self.record = FlightRecord()
        self._settled_since: float | None = None
        self._settled_off_plan = False
        #: the vehicles' braking against the separation's (:func:`gcs.braking.braking_report`),
        #: once every vehicle answered or ANSWER_WAIT_S passed; None until then
        self.braking: dict | None = None
        self._braking_asked_at = -math.inf
        self._braking_first_ask: float | None = None
        self._last_snapshot_sim = -math.inf
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self.selector = selectors.DefaultSelector()
        self.selector.register(self._wake_r, selectors.EVENT_READ, None)
        for fd, k in self.vehicles.filenos():
            self.selector.register(fd, selectors.EVENT_READ, k)
        name = fleet.name
        self._mission_pub = session.declare_publisher(
            keys.mission(name), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._mission_q = session.declare_queryable(keys.mission(name), self._on_mission_query)
        self._status_q = session.declare_queryable(keys.gcs_status(name), self._on_status_query)
        self._cmd_q = session.declare_queryable(f"{keys.fleet_root(name)}/cmd/*", self._on_command)
        # the fleet's states and coverage reports (over a thousand samples a second) wait in
        # ring channels that step() drains: no Python callback on zenoh's threads for them
        self._state_sub = session.declare_subscriber(
            keys.all_agent_states(name), zenoh.handlers.RingChannel(INBOX_RING)
        )
        self._cov_sub = session.declare_subscriber(
            keys.all_agent_coverage(name), zenoh.handlers.RingChannel(INBOX_RING)
        )
        self._alive_sub = session.liveliness().declare_subscriber(
            keys.alive(name, "bridge", "*"), lambda s: self._queue("alive", s), history=True
        )
        self._token = session.liveliness().declare_token(keys.alive(name, "gcs"))
        self.published = False
        self._report_plan()
        if not bring_up:
            self.stage_index = len(STAGES)
            self.mission = self.mission.with_phase(MissionPhase.COVERAGE)
            self.publish_mission()

    # ------------------------------------------------------------------------------ mission

    def _mission(self, version: int, phase: str) -> Mission:
        return mission_for(self.fleet, version, phase, self.time_scale)

    def publish_mission(self) -> None:
        self.published = True
        self._mission_pub.put(self.mission.encode())
        if self.recorder is not None:
            self.recorder.mission(self._t_ns(), self.mission)

    def _t_ns(self, sim_s: float | None = None) -> int:
        """Log time: the simulation clock (the vehicles' ``time_boot_ms``) in nanoseconds."""
        return round((self._sim_now_s if sim_s is None else sim_s) * 1e9)

    def _record_mavlink(self, agent_id: int, msg, direction: str) -> None:
        boot_ms = getattr(msg, "time_boot_ms", None) if direction == "rx" else None
        t_ns = boot_ms * 1_000_000 if isinstance(boot_ms, int) else self._t_ns()
        self.recorder.mavlink(t_ns, agent_id, msg, direction)

    def set_phase(self, phase: str, why: str) -> None:
        if self.mission.phase != phase:
            self.mission = self.mission.with_phase(phase)
            self.event("phase", f"{phase}: {why}")
            self.publish_mission()

    def update_mission(self, fleet: Fleet) -> None:
        """A new geometry (or targets) mid-flight: a new mission version, same phase."""
        self.fleet = fleet
        self.plan = plan_for(fleet, self.targets)
        self.mission = self._mission(self.mission.version + 1, self.mission.phase)
        self._report_plan()
        if self.recorder is not None:
            self.recorder.plan(self._t_ns(), self.plan, self.targets)
        self.converged_sim_s = None
        self._settled_since = None
        self.event("mission", f"version {self.mission.version}")
        self.publish_mission()

    # ---------------------------------------------------------------- zenoh callbacks (threads)

    def _queue(self, kind: str, item) -> None:
        self.inbox.append((kind, item))
        try:
            os.write(self._wake_w, b"\0")
        except BlockingIOError:
            pass

    def _on_mission_query(self, query) -> None:
        if self.published:  # while probing for a fleet already flying, say nothing
            query.reply(keys.mission(self.fleet.name), self.mission.encode())

    def _on_status_query(self, query) -> None:
        try:
            query.reply(keys.gcs_status(self.fleet.name), json.dumps(self.status()).encode())
        except Exception as exc:  # on zenoh's thread: answered with the reason, never raised
            log.exception("gcs status failed")
            query.reply_err(f"gcs status failed: {type(exc).__name__}".encode())

    def _on_command(self, query) -> None:
        verb = str(query.key_expr).rsplit("/", 1)[-1]
        raw = query.payload
        if raw is not None and len(raw) > MAX_FLEET_FILE_BYTES:  # refused before it is copied
            query.reply_err(b"the payload is too large")
            return
        payload = raw.to_bytes() if raw is not None else b""
        done = threading.Event()
        result: dict = {}
        self._queue("command", (verb, payload, done, result))
        done.wait(5.0)
        query.reply(
            query.key_expr, json.dumps(result or {"ok": False, "error": "the gcs did not answer"}).encode()
        )

    # ------------------------------------------------------------------------- loop thread

    def _fleet_agent(self, sample) -> int:
        """The agent id of a sample's key, one of this fleet's (else :class:`CodecError`): the
        tables of states and reports hold the fleet's agents, whoever publishes."""
        agent = keys.agent_id_of(str(sample.key_expr))
        if agent is None or not 1 <= agent <= self.fleet.network.n_agents:
            raise CodecError(f"key {str(sample.key_expr)[:80]!r} names no agent of this fleet")
        return agent

    def _drain(self) -> None:
        try:
            while os.read(self._wake_r, 4096):
                pass
        except BlockingIOError:
            pass
        while (sample := self._state_sub.try_recv()) is not None:
            try:
                agent = self._fleet_agent(sample)
                state = AgentState.decode(sample.payload.to_bytes(), expected_id=agent)
                self.states[state.agent_id] = state
                if self.recorder is not None:
                    self.recorder.agent_state(self._t_ns(state.sim_time_s), state)
            except CodecError as exc:
                self._rejected("state", exc)
            except Exception as exc:
                log.exception("unexpected error on a state message")
                self._rejected("state", exc)
        while (sample := self._cov_sub.try_recv()) is not None:
            try:
                cov = Coverage.decode(sample.payload.to_bytes(), expected_id=self._fleet_agent(sample))
                self.coverage[cov.agent_id] = cov
                if self.recorder is not None:
                    self.recorder.coverage(self._t_ns(cov.sim_time_s), cov)
            except CodecError as exc:
                self._rejected("coverage", exc)
            except Exception as exc:
                log.exception("unexpected error on a coverage message")
                self._rejected("coverage", exc)
        while self.inbox:
            kind, item = self.inbox.popleft()
            try:
                if kind == "alive":
                    agent = parse_agent_id(str(item.key_expr).rsplit("/", 1)[-1])
                    if agent is not None and agent <= self.fleet.network.n_agents:
                        if item.kind == zenoh.SampleKind.PUT:
                            self.alive_bridges.add(agent)
                        else:
                            self.alive_bridges.discard(agent)
                            self.event("bridge", f"bridge {agent} vanished")
                elif kind == "command":
                    verb, payload, done, result = item
                    try:
                        result.update(self.command(verb, payload))
                    except Exception as exc:  # refused with its reason; the fleet flies on
                        log.exception("command %r failed", verb)
                        result.update({"ok": False, "error": f"{verb} failed: {type(exc).__name__}: {exc}"})
                    finally:
                        done.set()
            except CodecError as exc:
                self._rejected(kind, exc)
            except Exception as exc:  # a payload nothing foresaw: counted, never the end of the gcs
                log.exception("unexpected error on a %s message", kind)
                self._rejected(kind, exc)
        for agent, text in self.vehicles.events:
            self.event("vehicle", f"{agent}: {text}")
        self.vehicles.events.clear()

    def _rejected(self, kind: str, exc: Exception) -> None:
        self.rejected += 1
        if self.rejected <= 10 or self.rejected % 1000 == 0:
            log.warning("rejected a %s payload (%d so far): %s", kind, self.rejected, exc)

    def _report_plan(self) -> None:
        """Say what the plan is, and plainly where the separation cannot be kept at it."""
        doc = {
            "plan": report.plan_section(self.plan, self.targets, 0.0),
            "agents": report.agents_section(self.plan),
        }
        sep = doc["plan"]["separation"]
        self.event(
            "plan",
            f"closest pair {sep['min_pair_m']:.2f} m, {len(sep['pushed'])} follower(s) placed clear, "
            f"{len(sep['blocked'])} zone(s) too small for the separation",
        )
        for note in report.plan_notes(doc):
            if note.startswith("WARNING"):
                log.warning("%s", note)
                self.event("plan", note)

    def event(self, kind: str, text: str) -> None:
        sim = self.sim_time_s()
        self.events.append({"t_s": round(sim, 3), "wall": time.time(), "kind": kind, "text": text})
        log.info("%s: %s", kind, text)
        if self.recorder is not None:
            self.recorder.event(self._t_ns(sim), kind, text)

    def command(self, verb: str, payload: bytes = b"") -> dict:
        """An operator command: hold, resume, land, rtl, update (a new fleet file's geometry as
        the payload), start (coverage again after a hold or a stop)."""
        if verb == "update":
            return self._update_from(payload)
        if verb == "hold":
            self.set_phase(MissionPhase.HOLD, "operator")
        elif verb == "resume":
            self.set_phase(MissionPhase.COVERAGE, "operator")
        elif verb == "land":
            self.land_all("operator")
        elif verb == "rtl":
            self.set_phase(MissionPhase.RTL, "operator")
            for k in range(len(self.vehicles.views)):
                self.vehicles.set_mode(k, CopterMode.RTL)
        elif verb == "start":
            if self.stage_index < len(STAGES):
                return {"ok": False, "error": f"the fleet is still in stage {STAGES[self.stage_index].name}"}
            self.set_phase(MissionPhase.COVERAGE, "operator")
        else:
            return {"ok": False, "error": f"unknown command {verb!r}"}
        return {"ok": True, "phase": self.mission.phase}

    def _update_from(self, payload: bytes) -> dict:
        """``gcs cmd update``: a fleet file's text; same fleet, same vehicles, new mission."""
        from fleet.errors import FleetError
        from fleet.fleetfile import load

        if len(payload) > MAX_FLEET_FILE_BYTES:
            return {"ok": False, "error": "the fleet file is too large"}
        folder = self.fleet.path.parent
        tmp = folder / f".update-{os.getpid()}-{time.time_ns()}.toml"
        try:
            tmp.write_bytes(payload)
            fleet = load(tmp)
        except (FleetError, OSError) as exc:
            return {"ok": False, "error": str(exc).replace(str(tmp), "the update")}
        finally:
            tmp.unlink(missing_ok=True)
        if fleet.name != self.fleet.name:
            return {"ok": False, "error": f"the update is for fleet {fleet.name!r}, not {self.fleet.name!r}"}
        old = [(v.host, v.port, v.system_id) for v in self.fleet.vehicles]
        if [(v.host, v.port, v.system_id) for v in fleet.vehicles] != old:
            return {
                "ok": False,
                "error": "the update must keep the same vehicles (count, endpoints and system ids)",
            }
        self.update_mission(fleet)
        return {"ok": True, "phase": self.mission.phase, "version": self.mission.version}

    def land_all(self, why: str) -> None:
        self.set_phase(MissionPhase.LAND, why)
        for k in range(len(self.vehicles.views)):
            self.vehicles.set_mode(k, CopterMode.LAND)

    def sim_time_s(self) -> float:
        times = [v.sim_time_s for v in self.vehicles.views if v.pos_m is not None]
        return max(times) if times else 0.0

    def coverage_time_s(self) -> float | None:
        """Simulated seconds since coverage started (None before)."""
        return None if self.coverage_start_sim_s is None else self.sim_time_s() - self.coverage_start_sim_s

    def step(self, timeout_s: float = 0.02) -> None:
        """One round: serve I/O, advance the bring-up, supervise.

        The round takes in everything that is ready, then rests ``BATCH_S`` so that the next
        round finds a batch of datagrams instead of waking for each of 57 vehicles' telemetry.
        """
        ready = self.selector.select(timeout_s)
        now = time.time()
        for key, _ in ready:
            if key.data is not None:
                self.vehicles.service(key.data, now)
        self._sim_now_s = self.sim_time_s()
        self._drain()
        now = time.time()
        self.vehicles.keepalive(now)
        if (
            self.stage_index < len(STAGES)
            and self.stage_failed is None
            and self.mission.phase not in (MissionPhase.LAND, MissionPhase.RTL)
        ):
            self._advance(now)
        self._watch_braking(now)
        self._supervise()
        time.sleep(BATCH_S)

    def _watch_braking(self, now: float) -> None:
        """Ask the live vehicles for ``WPNAV_ACCEL`` (once a second until each answered) and,
        when all did or ``ANSWER_WAIT_S`` passed, say plainly which brake softer than the
        separation counts on."""
        sep = self.fleet.mission.separation
        if self.braking is not None or sep is None:
            return
        views = self.vehicles.views
        missing = [k for k, v in enumerate(views) if BRAKING_PARAM not in v.params]
        if self._braking_first_ask is None:
            if not any(v.alive(now) for v in views):
                return
            self._braking_first_ask = now
        waited = now - self._braking_first_ask > ANSWER_WAIT_S / min(self.time_scale, 1.0)
        if missing and not waited:
            if now - self._braking_asked_at >= 1.0:
                self._braking_asked_at = now
                for k in missing:
                    if views[k].alive(now):
                        self.vehicles.request_param(k, BRAKING_PARAM)
            return
        self.braking = braking_report(
            sep.brake_m_s2, {v.agent_id: v.params.get(BRAKING_PARAM) for v in views}
        )
        for line in braking_warnings(self.braking):
            self.event("separation", f"WARNING: {line}")
        if self.braking["ok"]:
            self.event(
                "separation",
                f"every vehicle brakes at {BRAKING_PARAM} >= brake_m_s2 {sep.brake_m_s2:g} m/s², as the separation counts on",
            )

    # ------------------------------------------------------------------------- bring-up

    def _late_probe(self, now: float, stage: Stage) -> list[int] | None:
        return [] if self._probe(now, stage) else None

    def _late_links(self, now: float, stage: Stage) -> list[int]:
        views = self.vehicles.views
        late = [v.agent_id for v in views if not v.alive(now) or v.pos_m is None]
        return late + [
            a for a in range(1, len(views) + 1) if a not in self.alive_bridges or a not in self.states
        ]

    def _late_guided(self, now: float, stage: Stage) -> list[int]:
        late = [v.agent_id for v in self.vehicles.views if v.mode != CopterMode.GUIDED]
        self._resend(late, lambda k: self.vehicles.set_mode(k, CopterMode.GUIDED), now)
        return late

    def _late_arm(self, now: float, stage: Stage) -> list[int]:
        late = [v.agent_id for v in self.vehicles.views if not v.armed]
        self._resend(late, self.vehicles.arm, now)
        return late

    def _late_takeoff(self, now: float, stage: Stage) -> list[int]:
        views, alt = self.vehicles.views, self.fleet.mission.altitude_m
        late = [v.agent_id for v in views if v.pos_m is None or abs(v.pos_m[2] - alt) > 0.3]
        # not landed_state alone: it flickers while motors spool on the ground
        climbing = {
            v.agent_id
            for v in views
            if v.acks.get(M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_ACCEPTED
            or v.landed_state == TAKEOFF
            or (v.pos_m is not None and v.pos_m[2] > 0.5)
        }
        self._resend([a for a in late if a not in climbing], lambda k: self.vehicles.takeoff(k, alt), now)
        return late

    def _late_coverage(self, now: float, stage: Stage) -> list[int]:
        self.set_phase(MissionPhase.COVERAGE, "fleet at mission altitude")
        if self.coverage_start_sim_s is None:
            self.coverage_start_sim_s = self.sim_time_s()
        return [
            a
            for a in range(1, len(self.vehicles.views) + 1)
            if self.states.get(a) is None or self.states[a].status != BridgeStatus.ACTIVE
        ]

    def _advance(self, now: float) -> None:
        stage = STAGES[self.stage_index]
        late = self._late_in[stage.name](now, stage)
        if late is None:
            return
        if not late:
            self.event("stage", f"{stage.name} done in {now - self.stage_started:.1f} s")
            self.stage_index += 1
            self.stage_started = now
            self._resent_at = -math.inf
            return
        limit_s = self._stage_limit_s(stage)
        if now - self.stage_started > limit_s:
            self.stage_failed = f"stage {stage.name} timed out after {limit_s:.0f} s; late: {ids_text(late)}"
            self.event("stage", self.stage_failed)

    def _stage_limit_s(self, stage: Stage) -> float:
        """A stage's timeout in wall seconds: the vehicles' stages (GUIDED, arming, takeoff,
        coverage start) take simulated time, so a fleet simulated slower than real time gets
        proportionally longer; starting processes and links is wall time."""
        if stage.name in (BringupStage.PROBE, BringupStage.LINKS):
            return stage.timeout_s
        return stage.timeout_s / min(self.time_scale, 1.0)

    def _probe(self, now: float, stage: Stage) -> bool:
        """Is the fleet already flying a mission (a restarted gcs)? Bridges that have one
        publish their states; then this gcs takes the fleet over where it is, with a newer
        mission version, instead of bringing it up again. Returns True when the probe is over."""
        flying = [s for s in self.states.values() if s.version >= 1 and s.status in FLYING_STATUSES]
        if not flying and now - self.stage_started < stage.timeout_s:
            return False
        if flying and len(flying) < len(self.vehicles.views) and now - self.stage_started < 1.5:
            return False  # a moment more to hear every bridge
        if flying:
            version = max(s.version for s in flying) + 1
            phase = (
                MissionPhase.COVERAGE
                if any(s.status in COVERING_STATUSES for s in flying)
                else MissionPhase.HOLD
            )
            self.mission = self._mission(version, phase)
            self.event(
                "probe",
                f"fleet already flying mission v{version - 1} ({len(flying)} bridges): taking it over as v{version}",
            )
            self.publish_mission()
            self.stage_index = len(STAGES)  # flying already: no GUIDED, arm or takeoff again
            self.stage_started = now
            self.coverage_start_sim_s = self.sim_time_s()
            return False
        self.publish_mission()
        return True

    def _resend(self, late: list[int], send, now: float) -> None:
        if now - getattr(self, "_resent_at", -math.inf) < 1.0:
            return
        self._resent_at = now
        for agent in late:
            send(agent - 1)

    @property
    def flying(self) -> bool:
        return self.stage_index >= len(STAGES)

    # ------------------------------------------------------------------------ supervision

    def setpoints(self) -> np.ndarray:
        n = len(self.vehicles.views)
        out = np.full((n, 3), math.nan)
        for agent, cov in self.coverage.items():
            if 1 <= agent <= n:
                out[agent - 1] = cov.setpoint_m
        return out

    def _supervise(self) -> None:
        sim = self._sim_now_s
        if sim - self._last_snapshot_sim < 1.0 / SNAPSHOT_RATE_HZ:
            return
        self._last_snapshot_sim = sim
        pos = self.vehicles.positions(at_sim_s=sim)
        sp = self.setpoints()
        if self.recorder is not None:
            self.recorder.fleet_snapshot(self._t_ns(sim), pos, sp)
        if self.coverage_start_sim_s is None:
            return
        self.record.add(sim - self.coverage_start_sim_s, pos, sp)
        if self.mission.phase != MissionPhase.COVERAGE or np.isnan(pos).any() or np.isnan(sp).any():
            self._settled_since = None
            return
        err = np.linalg.norm(pos - sp, axis=1).max()
        if len(self.record.setpoints) >= 2:
            moved = (
                np.linalg.norm(self.record.setpoints[-1] - self.record.setpoints[-2], axis=1).max()
                * SNAPSHOT_RATE_HZ
            )
        else:
            moved = math.inf
        if err < SETTLE_ERROR_M and moved < SETTLE_SPEED_M_S:
            if self._settled_since is None:
                self._settled_since = sim
            if self.converged_sim_s is None and sim - self._settled_since >= SETTLE_FOR_S:
                to_plan = np.linalg.norm(pos - self.plan.desired_positions, axis=1)
                worst = int(np.argmax(to_plan))
                settled_s = self._settled_since - self.coverage_start_sim_s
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

    def status(self) -> dict:
        """The live fleet table (the ``gcs/status`` answer)."""
        now = time.time()
        stage = STAGES[self.stage_index].name if self.stage_index < len(STAGES) else "flying"
        rows = []
        for view in self.vehicles.views:
            a = view.agent_id
            cov = self.coverage.get(a)
            pos = view.pos_m
            desired = self.plan.desired_positions[a - 1]
            sp = np.array(cov.setpoint_m) if cov is not None else None
            rows.append(
                {
                    "id": a,
                    "role": self.fleet.network.role(a),
                    "link": "ok" if view.alive(now) else "lost",
                    "link_rate_hz": round(view.rate_hz(now), 1),
                    "link_rejected": self.vehicles.links[a - 1].link.stats.rejected,
                    "mode": mode_name(view.mode),
                    "armed": view.armed,
                    "bridge": self._bridge_status(a, now),
                    "bridge_rejected": None if a not in self.states else self.states[a].rejected,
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
            "fleet": self.fleet.name,
            "mission_version": self.mission.version,
            "phase": self.mission.phase,
            "stage": stage,
            "stage_failed": self.stage_failed,
            "braking": self.braking,
            "sim_time_s": round(self.sim_time_s(), 3),
            "coverage_time_s": None
            if self.coverage_start_sim_s is None
            else round(self.sim_time_s() - self.coverage_start_sim_s, 3),
            "converged_s": self.converged_sim_s,
            "rejected_payloads": self.rejected,
            "recorder": None if self.recorder is None else self.recorder.stats(),
            "agents": rows,
            "events": self.events[-20:],
        }

    def _bridge_status(self, agent: int, now: float) -> str:
        """What the bridge last said of itself, or ``gone`` (its liveliness token vanished),
        ``stale`` (no state for longer than the mission's stale time), ``absent`` (never seen)."""
        st = self.states.get(agent)
        alive = agent in self.alive_bridges
        if st is None:
            return "alive" if alive else "absent"
        if not alive:
            return "gone"
        if (now - st.wall_time_s) * self.time_scale > max(1.0, self.mission.stale_after_s):
            return "stale"
        return st.status

    def flight_metrics(self) -> dict:
        """The flight against the plan, counted from coverage start."""
        rec = self.record
        if not rec.t_s:
            return {}
        t = np.array(rec.t_s)
        pos = np.array(rec.positions)
        ok = ~np.isnan(pos).any(axis=(1, 2))
        t, pos = t[ok], pos[ok]
        err = metrics.max_error(pos, self.plan.desired_positions)
        final = pos[-1]
        dim = self.fleet.mission.dim
        return {
            "braking": self.braking,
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
                metrics.locational_cost(
                    final[:, :dim], self.targets.positions[:, :dim], self.targets.intensity
                ),
                6,
            ),
        }

    def close(self) -> None:
        for entity in (
            self._mission_q,
            self._status_q,
            self._cmd_q,
            self._state_sub,
            self._cov_sub,
            self._alive_sub,
            self._token,
        ):
            try:
                entity.undeclare()
            except Exception:
                pass
        self.vehicles.close()
        self.selector.close()
        os.close(self._wake_r)
        os.close(self._wake_w)
