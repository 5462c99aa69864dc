"""Hosts one or more bridges in one process: the Zenoh session, the mission, the neighbours'
states, the sensor, and the tick that all bridges of the fleet keep in phase.

Every tick (``1 / (setpoint_rate_hz * pace)`` wall seconds, aligned to the wall clock so that
bridges on every host tick together; the pace is the mission's ``time_scale``, or the slower
pace the vehicles' clocks show, rounded to a :func:`fleet.simpace.pace_level`) each bridge
publishes its state; a few milliseconds
later, once its in-neighbours' states of this tick have arrived (or at the tick's deadline), it
decides and sends its setpoint, so a setpoint is built from states a few milliseconds old.

Zenoh delivers into ring channels that this one thread drains (no Python callbacks on zenoh's
threads, no GIL hand-offs); MAVLink datagrams wait in their sockets. Between ticks the process
sleeps.
"""

from __future__ import annotations

import logging
import math
import statistics
import threading
import time

import zenoh

from agent_bridge.bridge import Bridge
from fleet import keys
from fleet.codecs import AgentState, CodecError, Mission, Nearby, ZoneQuery, ZoneTargets
from fleet.simpace import WINDOW_S, level_scale, pace_level

log = logging.getLogger(__name__)

#: Layer l publishes its state l * LAYER_STEP_S after the tick (leaders at the tick, at most
#: half a period for the deepest layer): a follower's in-neighbours are all of lower layers, so
#: it decides on their states of this tick as they arrive, and the fleet's work is spread over
#: the tick instead of falling on one instant on every host.
LAYER_STEP_MAX_S = 0.006
#: After its in-neighbours' layer has published, first look for their states this much later ...
FIRST_LOOK_S = 0.0015
#: ... then every POLL_S, until the deadline: this share of the period, at most DEADLINE_MAX_S.
POLL_S = 0.001
DEADLINE_SHARE = 0.4
DEADLINE_MAX_S = 0.02
#: How often to ask for the mission while none has come.
MISSION_RETRY_S = 1.0
#: Coverage reports every this many ticks (states go every tick).
COVERAGE_EVERY = 4
#: Samples a neighbour's ring channel keeps (only the newest matters).
RING = 16
#: Wall seconds a tick level is kept once taken (a new measurement window).
LEVEL_HOLD_S = WINDOW_S


class BridgeHost:
    """The loop that runs bridges.

    Args:
        session: an open Zenoh session (client of the fleet's router).
        bridges: the bridges to host (each with its own MAVLink link).
        fleet_name: the fleet to follow; None takes the first mission that names the agents.
    """

    def __init__(self, session: zenoh.Session, bridges: list[Bridge], fleet_name: str | None = None) -> None:
        self.session = session
        self.bridges = {b.agent_id: b for b in bridges}
        self.fleet_name = fleet_name
        self.stop_event = threading.Event()
        self.rejected = 0
        self.mission: Mission | None = None
        self._subscribers: dict[int, zenoh.Subscriber] = {}
        self._publishers: dict[tuple[str, int], zenoh.Publisher] = {}
        self._nearby_subs: dict[int, zenoh.Subscriber] = {}
        self._tokens: dict[int, object] = {}
        self._gcs_sub = None
        self._gcs_tokens = 0
        self._queries: list[tuple[int | None, ZoneQuery | None, object]] = []
        mission_key = keys.mission(fleet_name) if fleet_name else f"{keys.PREFIX}/*/mission"
        self._mission_key = mission_key
        self._mission_sub = session.declare_subscriber(mission_key, zenoh.handlers.FifoChannel(64))
        self._last_mission_ask = -math.inf
        self._tick_count = 0
        self._layer: dict[int, int] = {}
        #: the tick's pace level (0: the mission's time_scale), see fleet.simpace
        self.pace_level = 0
        self._level_since = -math.inf
        self._scale = 1.0
        #: (tick wall time, ms late) of every tick this process woke for half a period late
        self.late_ticks: list[tuple[float, float]] = []

    # ------------------------------------------------------------------------ Zenoh input

    def _take_in(self) -> None:
        """Everything the channels hold: missions, neighbours' states, sensor answers."""
        while (sample := self._mission_sub.try_recv()) is not None:
            self._guard("mission", self._mission_payload, sample.payload.to_bytes())
        now = time.time()
        self._take_gcs_liveliness(now)
        for agent_id, sub in self._nearby_subs.items():
            self._newest_valid(sub, "nearby", self._nearby_payload, agent_id, now)
        for agent_id, sub in self._subscribers.items():
            self._newest_valid(sub, "state", self._state_payload, agent_id, now)
        still = []
        for agent_id, query, replies in self._queries:
            try:
                while (reply := replies.try_recv()) is not None:
                    if reply.ok is None:
                        continue
                    payload = reply.ok.payload.to_bytes()
                    if agent_id is None:
                        self._guard("mission", self._mission_payload, payload)
                    else:
                        self._guard("sensor", self._sensor_payload, payload, agent_id, query)
                still.append((agent_id, query, replies))
            except zenoh.ZError:  # the query is over (answered or timed out)
                if agent_id is not None:
                    self.bridges[agent_id].policy.query_pending_since = None
        self._queries = still

    def _newest_valid(self, sub, kind: str, handle, *args) -> None:
        """The newest sample of a ring channel that decodes: garbage published on the same
        key, however often, cannot hide the real one (each bad sample is counted)."""
        samples = []
        while (sample := sub.try_recv()) is not None:
            samples.append(sample)
        for sample in reversed(samples):
            if self._guard(kind, handle, sample.payload.to_bytes(), *args):
                return

    def _guard(self, kind: str, handle, *args) -> bool:
        """Handle one payload; a malformed or hostile one is counted, never raised. Returns
        whether it was taken."""
        try:
            handle(*args)
            return True
        except CodecError as exc:
            self.rejected += 1
            if self.rejected <= 10 or self.rejected % 1000 == 0:
                log.warning("rejected a %s payload (%d so far): %s", kind, self.rejected, exc)
            return False
        except Exception:  # a payload no decoder foresaw: counted, never the end of the bridges
            self.rejected += 1
            if self.rejected <= 10 or self.rejected % 1000 == 0:
                log.exception("unexpected error on a %s payload (%d rejected so far)", kind, self.rejected)
            return False

    def _mission_payload(self, payload: bytes) -> None:
        self._take_mission(Mission.decode(payload))

    def _state_payload(self, payload: bytes, agent_id: int, now: float) -> None:
        self._neighbour(AgentState.decode(payload, expected_id=agent_id), now)

    def _nearby_payload(self, payload: bytes, agent_id: int, now: float) -> None:
        self.bridges[agent_id].policy.on_nearby(Nearby.decode(payload, expected_id=agent_id), now)

    def _sensor_payload(self, payload: bytes, agent_id: int, query: ZoneQuery) -> None:
        self.bridges[agent_id].policy.on_sensor(query, ZoneTargets.decode(payload))

    def _neighbour(self, state: AgentState, now: float) -> None:
        for b in self.bridges.values():
            b.policy.on_neighbour(state, now)

    def _take_mission(self, mission: Mission) -> None:
        if self.fleet_name is not None and mission.fleet != self.fleet_name:
            return
        if not any(a in mission.agents for a in self.bridges):
            return
        old = self.mission
        if (
            old is not None
            and old.fleet == mission.fleet
            and (mission.version, mission.phase) == (old.version, old.phase)
        ):
            return
        if old is not None and old.fleet == mission.fleet and mission.version < old.version:
            return  # an older version arriving late
        self.mission = mission
        self.fleet_name = mission.fleet
        self._layer = mission_layers(mission)
        log.info("mission %s v%d phase %s", mission.fleet, mission.version, mission.phase)
        for b in self.bridges.values():
            b.policy.set_mission(mission)
        self._declare(mission)

    def _take_gcs_liveliness(self, now: float) -> None:
        """Count the ground station's liveliness tokens; tell the bridges when the last goes
        (their mission's ``on_gcs_loss`` says what they do about it)."""
        if self._gcs_sub is None:
            return
        was_alive = self._gcs_tokens > 0
        seen = False
        while (sample := self._gcs_sub.try_recv()) is not None:
            up = sample.kind == zenoh.SampleKind.PUT
            self._gcs_tokens = self._gcs_tokens + 1 if up else max(self._gcs_tokens - 1, 0)
            seen = True
        alive = self._gcs_tokens > 0
        if not seen or alive == was_alive:
            return
        for b in self.bridges.values():
            b.policy.gcs_lost_wall = None if alive else now
        if alive:
            log.info("ground station alive")
        else:
            log.warning("ground station lost")

    def _declare(self, mission: Mission) -> None:
        """Subscribe to exactly the in-neighbours' states; publishers and liveliness tokens."""
        wanted = {j for b in self.bridges.values() for j in b.policy.in_neighbours}
        for j in list(self._subscribers):
            if j not in wanted:
                self._subscribers.pop(j).undeclare()
        for j in wanted - set(self._subscribers):
            self._subscribers[j] = self.session.declare_subscriber(
                keys.agent_state(mission.fleet, j), zenoh.handlers.RingChannel(RING)
            )
        if self._gcs_sub is None:
            self._gcs_sub = self.session.liveliness().declare_subscriber(
                keys.alive(mission.fleet, "gcs"), zenoh.handlers.FifoChannel(64), history=True
            )
        for b in self.bridges.values():
            if b.agent_id in mission.agents and b.agent_id not in self._nearby_subs:
                self._nearby_subs[b.agent_id] = self.session.declare_subscriber(
                    keys.world_nearby(mission.fleet, b.agent_id), zenoh.handlers.RingChannel(2)
                )
            if b.agent_id in mission.agents and b.agent_id not in self._tokens:
                self._tokens[b.agent_id] = self.session.liveliness().declare_token(
                    keys.alive(mission.fleet, "bridge", str(b.agent_id))
                )
                self._publishers[("state", b.agent_id)] = self.session.declare_publisher(
                    keys.agent_state(mission.fleet, b.agent_id),
                    congestion_control=zenoh.CongestionControl.DROP,
                    express=True,
                )
                self._publishers[("coverage", b.agent_id)] = self.session.declare_publisher(
                    keys.agent_coverage(mission.fleet, b.agent_id),
                    congestion_control=zenoh.CongestionControl.DROP,
                )

    def _ask_mission(self, now: float) -> None:
        if self.mission is None and now - self._last_mission_ask >= MISSION_RETRY_S:
            self._last_mission_ask = now
            self._queries.append(
                (None, None, self.session.get(self._mission_key, zenoh.handlers.FifoChannel(8), timeout=1.0))
            )

    # ------------------------------------------------------------------------------- tick

    def _sleep_until(self, wall: float) -> bool:
        """Sleep until ``wall``; True if stopped meanwhile (a plain sleep costs less than an
        Event's wait, and a signal sets the flag within a tick)."""
        delay = wall - time.time()
        if delay > 0:
            time.sleep(delay)
        return self.stop_event.is_set()

    def run(self) -> None:
        """Tick until stopped."""
        while not self.stop_event.is_set():
            mission = self.mission
            rate = mission.setpoint_rate_hz * self._pace(mission) if mission else 20.0
            period = 1.0 / rate
            tick = math.floor(time.time() / period + 1.0) * period
            if self._sleep_until(tick) or self._tick(tick, period):
                break

    def _pace(self, mission: Mission) -> float:
        """The tick's speed factor: the mission's, or the level of the slower pace the hosted
        vehicles' clocks show (their median), so that the fleet decides at its rate per
        simulated second whatever pace the simulator keeps. A step up (the simulator runs
        faster than the tick) is taken at once; a step down only LEVEL_HOLD_S after the last
        change: the pace answers the level, and processes that changed level often would tick
        out of phase."""
        measured = [m for b in self.bridges.values() if (m := b.policy.pace.measured()) is not None]
        pace = statistics.median(measured) if measured else None
        level = pace_level(mission.time_scale, pace, self.pace_level)
        now = time.monotonic()
        if level < self.pace_level or (level > self.pace_level and now - self._level_since >= LEVEL_HOLD_S):
            log.info(
                "the vehicles' clocks run at %.3gx real time: ticking at %.3gx (the mission asks %.3gx)",
                pace,
                level_scale(mission.time_scale, level),
                mission.time_scale,
            )
            self.pace_level, self._level_since = level, now
        self._scale = level_scale(mission.time_scale, self.pace_level)
        return self._scale

    def _tick(self, tick: float, period: float) -> bool:
        """One tick: every bridge publishes its state at its layer's offset; leaders then decide,
        followers once their in-neighbours' states of this tick are in (or at a deadline).
        Returns True if stopped meanwhile."""
        self._tick_count += 1
        now = time.time()
        if now - tick > 0.5 * period and len(self.late_ticks) < 10_000:
            self.late_ticks.append((round(tick, 3), round((now - tick) * 1e3, 1)))
        self._take_in()
        self._ask_mission(now)
        layer = self._layer
        step = min(LAYER_STEP_MAX_S, 0.5 * period / max(1, max(layer.values(), default=1)))
        window = min(DEADLINE_SHARE * period, DEADLINE_MAX_S)
        publish = sorted(((tick + layer.get(a, 0) * step, a) for a in self.bridges), reverse=True)
        pending: dict[int, tuple[float, float]] = {}  # follower -> (first look, deadline)
        for b in self.bridges.values():
            b.service_link(now)
            if b.policy.spec is not None and b.policy.spec.role == "follower":
                start = tick + (layer.get(b.agent_id, 1) - 1) * step
                pending[b.agent_id] = (start + FIRST_LOOK_S, start + window)
        while publish or pending:
            now = time.time()
            while publish and publish[-1][0] <= now:
                b = self.bridges[publish.pop()[1]]
                b.service_link(now)
                state = b.own_state(time.time(), self.rejected)  # stamped as it leaves
                pub = self._publishers.get(("state", b.agent_id))
                if state is not None and pub is not None:
                    pub.put(state.encode())
                if b.policy.spec is None or b.policy.spec.role != "follower":
                    self._decide(b, time.time())  # leaders need nobody's state
            looking = [a for a, (first, _) in pending.items() if first <= now]
            if looking:
                self._take_in()
                now = time.time()
                for agent_id in looking:
                    b = self.bridges[agent_id]
                    if (
                        now >= pending[agent_id][1]
                        or b.policy.spec is None
                        or b.policy.neighbours_fresh(tick)
                    ):
                        self._decide(b, now)
                        del pending[agent_id]
            wake = [max(first, now + POLL_S) for first, _ in pending.values()]
            if publish:
                wake.append(publish[-1][0])
            if wake and self._sleep_until(min(wake)):
                return True
        return False

    def _decide(self, b: Bridge, now: float) -> None:
        policy = b.policy
        setpoint, query = policy.step(now)
        if policy.setpoint_due(now):
            st = policy.stats
            st.due += 1
            if st.last_due_wall is not None:  # the ticks due since the last, at this tick's rate
                st.ticks_due += (now - st.last_due_wall) * policy.mission.setpoint_rate_hz * self._scale
            st.first_due_wall = now if st.first_due_wall is None else st.first_due_wall
            st.last_due_wall = now
        if setpoint is not None:
            b.send_setpoint(setpoint, now)
            pub = self._publishers.get(("coverage", b.agent_id))
            if pub is not None and (self._tick_count % COVERAGE_EVERY == b.agent_id % COVERAGE_EVERY):
                pub.put(policy.coverage(setpoint).encode())
        if query is not None and self.mission is not None:
            replies = self.session.get(
                keys.world_targets(self.mission.fleet),
                zenoh.handlers.FifoChannel(4),
                payload=query.encode(),
                timeout=policy.query_timeout_wall_s(),
            )
            self._queries.append((b.agent_id, query, replies))

    def close(self) -> None:
        for token in self._tokens.values():
            try:
                token.undeclare()
            except Exception:
                pass
        for b in self.bridges.values():
            b.close()


def mission_layers(mission: Mission) -> dict[int, int]:
    """Each agent's layer (leaders 0; a follower one more than its deepest in-neighbour),
    from the mission's in-neighbour lists. A cycle (a hostile mission) counts as layer 1."""
    layer: dict[int, int] = {}
    for agent_id in mission.agents:
        stack = [agent_id]
        visiting: set[int] = set()
        while stack:
            a = stack[-1]
            if a in layer:
                stack.pop()
                continue
            nbrs = mission.agents[a].in_neighbours
            todo = [j for j in nbrs if j not in layer and j in mission.agents]
            if not nbrs:
                layer[a] = 0
            elif todo and a not in visiting:
                visiting.add(a)
                stack.extend(j for j in todo if j not in visiting)
                continue
            else:
                layer[a] = 1 + max((layer.get(j, 0) for j in nbrs), default=0)
            stack.pop()
    return layer
