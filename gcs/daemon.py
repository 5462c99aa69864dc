"""The ground-station daemon (``gcs run``): publishes the mission, brings the fleet up in
stages, supervises it, detects convergence, obeys operator commands and lands it on request.

One thread runs everything: a selector over the vehicles' MAVLink links and a wake pipe that
Zenoh's callbacks write to after queueing their samples. The station's parts: the bring-up
stages (:mod:`gcs.bringup`), the convergence watch and flight metrics (:mod:`gcs.convergence`),
the braking check (:mod:`gcs.brakingcheck`) and the status table (:mod:`gcs.fleetstatus`).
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

import numpy as np
import zenoh

from covernet.planning import Plan
from covernet.targets import Targets
from fleet import keys
from fleet.codecs import AgentState, CodecError, Coverage, Mission
from fleet.fleetfile import MAX_FLEET_FILE_BYTES, Fleet
from fleet.ids import parse_agent_id
from fleet.states import CopterMode, MissionPhase
from gcs import report
from gcs.brakingcheck import BrakingCheck
from gcs.bringup import STAGES, BringUp, Stage  # noqa: F401  (Stage: importers of gcs.daemon)
from gcs.convergence import (  # noqa: F401  (the SETTLE_ figures: importers of gcs.daemon)
    SETTLE_ERROR_M,
    SETTLE_FOR_S,
    SETTLE_SPEED_M_S,
    SNAPSHOT_RATE_HZ,
    Convergence,
    FlightRecord,
)
from gcs.fleetstatus import fleet_status
from gcs.liveview import STATUS_TOPIC
from gcs.mission import mission_for, plan_for
from gcs.recorder import FlightRecorder
from gcs.vehicles import VehicleLinks

log = logging.getLogger(__name__)

#: Rest between the daemon's rounds, wall seconds (telemetry is read in batches).
BATCH_S = 0.01
#: Samples the states' and coverage reports' ring channels keep between two rounds.
INBOX_RING = 8192
#: How long an operator command waits for the daemon's loop to carry it out, wall seconds.
COMMAND_WAIT_S = 5.0
#: The live view's status channel: at most one document per this many wall seconds.
STATUS_INTERVAL_S = 1.0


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
        self.bringup = BringUp(self)
        #: when coverage started, simulated seconds (None before)
        self.coverage_start_sim_s: float | None = None
        self.convergence = Convergence(self.event)
        self.braking_check = BrakingCheck(self.vehicles, time_scale, self.event)
        self._last_snapshot_sim = -math.inf
        self._last_status_wall = -math.inf
        self.live = None if recorder is None else recorder.live
        if self.live is not None:
            self.live.serve_commands(self.operator_command)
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
            self.bringup.index = len(STAGES)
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
        self.convergence.restart()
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
        query.reply(query.key_expr, json.dumps(self.operator_command(verb, payload)).encode())

    def operator_command(self, verb: str, payload: bytes = b"") -> dict:
        """Carry out an operator command on the daemon's loop and wait for its answer (at most
        :data:`COMMAND_WAIT_S`): what ``gcs cmd`` and the live view's services call, from
        another thread than the loop's.

        Returns:
            :meth:`command`'s answer, or ``{"ok": False, "error": ...}`` if the loop did not
            answer in time.
        """
        done = threading.Event()
        result: dict = {}
        self._queue("command", (verb, payload, done, result))
        done.wait(COMMAND_WAIT_S)
        return dict(result) or {"ok": False, "error": "the gcs did not answer"}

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
        quiet_modes = self.stage_index < len(STAGES) or self.mission.phase in (
            MissionPhase.LAND,
            MissionPhase.RTL,
        )
        for agent, text in self.vehicles.events:
            # the modes the bring-up and a landing command, vehicle by vehicle: the stage's one
            # line says it for all (-v shows each); a mode change in flight is news
            self.event("vehicle", f"{agent}: {text}", quiet=quiet_modes and text.startswith("mode "))
        self.vehicles.events.clear()

    def _rejected(self, kind: str, exc: Exception) -> None:
        self.rejected += 1
        if self.rejected <= 10 or self.rejected % 1000 == 0:
            log.warning("rejected a %s payload (%d so far): %s", kind, self.rejected, exc)

    def _report_plan(self) -> None:
        """Say what the plan is, and plainly where the separation cannot be kept at it."""
        plan = report.plan_section(self.plan, self.targets, 0.0)
        sep = plan.separation
        self.event(
            "plan",
            f"closest pair {sep.min_pair_m:.2f} m, {len(sep.pushed)} follower(s) placed clear, "
            f"{len(sep.blocked)} zone(s) too small for the separation",
        )
        for note in report.plan_notes(plan, report.agents_section(self.plan)):
            if note.startswith("WARNING"):
                log.warning("%s", note)
                self.event("plan", note)

    def event(self, kind: str, text: str, quiet: bool = False) -> None:
        """Note an event: the status's events, the flight log, and the console (at debug level
        if ``quiet``: only with ``-v``)."""
        sim = self.sim_time_s()
        self.events.append({"t_s": round(sim, 3), "wall": time.time(), "kind": kind, "text": text})
        log.log(logging.DEBUG if quiet else logging.INFO, "%s: %s", kind, text)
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
            self.bringup.advance(now)
        self.braking_check.step(now, self.fleet.mission.separation)
        self._supervise()
        time.sleep(BATCH_S)

    @property
    def braking(self) -> dict | None:
        """The vehicles' braking against the separation's (:func:`gcs.braking.braking_report`),
        once every vehicle answered or ANSWER_WAIT_S passed; None until then."""
        return self.braking_check.report

    # ------------------------------------------------------------------------- bring-up

    @property
    def stage_index(self) -> int:
        """The bring-up's current stage, an index into STAGES (len(STAGES): flying)."""
        return self.bringup.index

    @property
    def stage_started(self) -> float:
        """When the current bring-up stage began, wall seconds (``time.time()``)."""
        return self.bringup.started

    @property
    def stage_failed(self) -> str | None:
        """Why the bring-up stopped (a stage timed out, with the late vehicles), or None."""
        return self.bringup.failed

    @property
    def flying(self) -> bool:
        """The bring-up is over: the fleet flies."""
        return self.bringup.done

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
        live = self.live
        if live is not None and time.time() - self._last_status_wall >= STATUS_INTERVAL_S:
            self._last_status_wall = time.time()
            if live.wants(STATUS_TOPIC):
                live.publish_status(self.status())
        if self.coverage_start_sim_s is None:
            return
        self.convergence.add(
            sim,
            self.coverage_start_sim_s,
            pos,
            sp,
            self.mission.phase == MissionPhase.COVERAGE,
            self.plan.desired_positions,
        )

    @property
    def record(self) -> FlightRecord:
        """The fleet's snapshots from coverage start."""
        return self.convergence.record

    @property
    def converged_sim_s(self) -> float | None:
        """Simulated seconds from coverage start to the settling that converged, or None."""
        return self.convergence.converged_sim_s

    def status(self) -> dict:
        """The live fleet table (the ``gcs/status`` answer, :func:`gcs.fleetstatus.fleet_status`)."""
        return fleet_status(self)

    def flight_metrics(self) -> dict:
        """The flight against the plan, counted from coverage start
        (:meth:`gcs.convergence.Convergence.metrics`)."""
        return self.convergence.metrics(
            self.plan.desired_positions, self.targets, self.fleet.mission.dim, self.braking
        )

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
