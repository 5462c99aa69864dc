"""The flight log model: what a covernet MCAP log says, decoded in one streaming pass
(:func:`load`), and the agents' states put on one time grid from coverage start
(:func:`grid_of`: their own sample times when they all share them, as in a dry run; else a
uniform grid at the state rate, each agent interpolated linearly).

The network is rebuilt from the log's ``covernet.fleet`` metadata: no fleet file is needed.
"""

from __future__ import annotations

import json
import math
from array import array
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from covernet.errors import CovernetError
from covernet.law import STATE_NAMES
from covernet.network import Network, build_network
from covernet.planning import Plan
from covernet.simulate import Flight
from covernet.targets import Targets
from fleet import logmessages
from fleet.codecs import AgentState, CodecError, Coverage, Mission
from fleet.states import MissionPhase
from gcs.logread import LogError, LogScan
from gcs.recorder import COVERAGE_START, FLEET_METADATA

#: The uniform review grid has at most this many samples (its step grows for long flights).
MAX_GRID_SAMPLES = 200_000
#: An agent with no state at all is parked this far out so it cannot set the separation.
_FAR_M = 1.0e7
_STATE_CODES = {name: code for code, name in STATE_NAMES.items()}
SETPOINT_MSG = "SET_POSITION_TARGET_LOCAL_NED"

# ------------------------------------------------------------------------------- the model


@dataclass
class StateSeries:
    """One agent's ``/agent/<id>/state`` messages: log time, position (map frame, metres),
    bridge wall clock, and how often each status was reported."""

    t_ns: array = field(default_factory=lambda: array("q"))
    x: array = field(default_factory=lambda: array("d"))
    y: array = field(default_factory=lambda: array("d"))
    z: array = field(default_factory=lambda: array("d"))
    wall_first: float | None = None
    wall_last: float | None = None
    statuses: Counter = field(default_factory=Counter)

    def positions(self) -> np.ndarray:
        return np.column_stack([np.frombuffer(a, dtype=float) for a in (self.x, self.y, self.z)])


@dataclass
class CoverageSeries:
    """One agent's ``/agent/<id>/coverage`` messages; weights in the network's in-neighbour
    order (NaN for a neighbour a message does not name)."""

    t_ns: array = field(default_factory=lambda: array("q"))
    weights: list[array] = field(default_factory=list)
    zone_count: array = field(default_factory=lambda: array("q"))
    zone_state: array = field(default_factory=lambda: array("b"))
    sx: array = field(default_factory=lambda: array("d"))
    sy: array = field(default_factory=lambda: array("d"))
    sz: array = field(default_factory=lambda: array("d"))
    sent: array = field(default_factory=lambda: array("q"))  # setpoints sent so far (0: not reported)
    statuses: Counter = field(default_factory=Counter)


@dataclass
class LinkSeries:
    """One vehicle's recorded MAVLink traffic."""

    rx: int = 0
    tx: int = 0
    rx_types: Counter = field(default_factory=Counter)
    tx_types: Counter = field(default_factory=Counter)
    seq_gaps: int = 0
    duplicates: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    longest_silence_ns: int = 0
    setpoint_t_ns: array = field(default_factory=lambda: array("q"))
    _last_seq: dict = field(default_factory=dict)

    def add_rx(self, t_ns: int, key: tuple[int, int], seq: int, kind: str) -> None:
        self.rx += 1
        self.rx_types[kind] += 1
        if self.last_ns is not None and t_ns - self.last_ns > self.longest_silence_ns:
            self.longest_silence_ns = t_ns - self.last_ns
        if self.first_ns is None:
            self.first_ns = t_ns
        self.last_ns = t_ns if self.last_ns is None else max(self.last_ns, t_ns)
        prev = self._last_seq.get(key)
        if prev is not None:
            d = (seq - prev) & 0xFF
            if d == 0:
                self.duplicates += 1
            else:
                self.seq_gaps += d - 1
        self._last_seq[key] = seq


@dataclass
class FlightLog:
    """What a flight log says, decoded for review."""

    path: Path
    scan: LogScan
    meta: dict[str, Any]
    network: Network | None
    mission_info: dict[str, Any]
    missions: list[tuple[int, Mission]] = field(default_factory=list)
    plans: list[tuple[int, dict[str, Any]]] = field(default_factory=list)
    targets: Targets | None = None
    states: dict[int, StateSeries] = field(default_factory=dict)
    coverage: dict[int, CoverageSeries] = field(default_factory=dict)
    links: dict[int, LinkSeries] = field(default_factory=dict)
    events: list[tuple[int, str, str]] = field(default_factory=list)
    topics: Counter = field(default_factory=Counter)
    undecodable: int = 0

    @property
    def warning(self) -> str | None:
        return self.scan.warning()

    @property
    def n_agents(self) -> int:
        if self.network is not None:
            return self.network.n_agents
        ids = set(self.states) | set(self.coverage)
        return max(ids) if ids else 0

    def coverage_start(self) -> tuple[int, str]:
        """Log time of coverage start and where it came from: the ``coverage-start`` event, the
        first mission in phase coverage, or the first agent state (``log-start``)."""
        for t, kind, _ in self.events:
            if kind == COVERAGE_START:
                return t, "event"
        for t, m in self.missions:
            if m.phase == MissionPhase.COVERAGE:
                return t, "mission"
        firsts = [s.t_ns[0] for s in self.states.values() if len(s.t_ns)]
        return (min(firsts) if firsts else (self.scan.first_log_time_ns or 0)), "log-start"

    def plan(self) -> Plan | None:
        """The last plan of the log as a :class:`covernet.planning.Plan` on the rebuilt network."""
        if not self.plans or self.network is None:
            return None
        net = self.network
        doc = self.plans[-1][1]
        by_id = {int(a["id"]): a for a in doc["agents"]}
        if len(by_id) != net.n_agents:
            raise LogError(f"{self.path}: the plan has {len(by_id)} agents, the network {net.n_agents}")
        desired = np.array([by_id[a]["desired_position"] for a in range(1, net.n_agents + 1)], dtype=float)
        first = net.first_follower
        rows = range(first, net.n_agents + 1)
        for a in rows:
            if tuple(by_id[a]["in_neighbours"]) != net.neighbours_of(a):
                raise LogError(
                    f"{self.path}: agent {a}'s in-neighbours in the plan differ from the network's"
                )
        k = net.dim + 1
        weights = np.array([by_id[a]["desired_weights"] for a in rows], dtype=float).reshape(-1, k)
        counts = np.array([int(by_id[a].get("zone_target_count", 0)) for a in rows], dtype=np.int64)
        state = np.array([str(by_id[a].get("zone_state", "ok")) for a in rows], dtype=object)
        return Plan(net, desired, weights, counts, state, str(doc.get("normalization", "weighted")))


def load(path: str | Path, progress: bool = False, links: bool = True) -> FlightLog:
    """Read a flight log in one streaming pass.

    Args:
        path: the ``.mcap`` file.
        progress: show progress on stderr for large files.
        links: decode MAVLink traffic (for the link statistics).

    Raises:
        LogError: not a readable MCAP file, or not a covernet flight log.
    """
    path = Path(path)
    scan = LogScan(path, progress=progress)
    log: FlightLog | None = None
    kinds: dict[int, tuple[str, str]] = {}
    for entry in scan:
        if log is None:
            log = _new_log(path, scan)
        cid = entry.channel_id
        kind = kinds.get(cid)
        if kind is None:
            kind = kinds[cid] = _classify(entry.topic)
        log.topics[entry.topic] += 1
        try:
            _decode(log, kind, entry.log_time_ns, entry.data, links)
        except (ValueError, KeyError, TypeError, IndexError, CodecError, CovernetError, msgspec.MsgspecError):
            log.undecodable += 1
    if log is None:
        scan_meta = scan.metadata  # a log with metadata but no message
        if FLEET_METADATA not in scan_meta:
            raise LogError(f"{path}: no message and no covernet.fleet metadata: not a covernet flight log")
        log = _new_log(path, scan)
    log.events.sort(key=lambda e: e[0])
    log.missions.sort(key=lambda m: m[0])
    return log


def _new_log(path: Path, scan: LogScan) -> FlightLog:
    meta = scan.metadata.get(FLEET_METADATA)
    if meta is None:
        raise LogError(f"{path}: no covernet.fleet metadata: not a covernet flight log")
    try:
        mission = json.loads(meta["mission"])
        table = json.loads(meta.get("network", "[]"))
    except (KeyError, json.JSONDecodeError) as exc:
        raise LogError(f"{path}: damaged covernet.fleet metadata ({exc})") from None
    network = _rebuild_network(mission, table)
    parsed: dict[str, Any] = {k: v for k, v in meta.items() if k not in ("mission", "network")}
    for key in ("home", "world"):
        if key in parsed:
            try:
                parsed[key] = json.loads(parsed[key])
            except json.JSONDecodeError:
                pass
    parsed["network"] = table
    return FlightLog(path=path, scan=scan, meta=parsed, network=network, mission_info=mission)


def _rebuild_network(mission: dict[str, Any], table: list[dict[str, Any]]) -> Network | None:
    """The network from the recorded geometry (the same code as the fleet file's), checked
    against the recorded in-neighbours; None if the geometry is missing or disagrees."""
    try:
        faces = mission.get("faces")
        net = build_network(
            np.array(mission["boundary"], dtype=float),
            np.array(mission["core"], dtype=float),
            int(mission["layers"]),
            float(mission["altitude_m"]),
            None if faces is None else np.array(faces, dtype=int),
        )
    except (KeyError, TypeError, ValueError, CovernetError):
        return None
    for a in table:
        if tuple(a.get("in_neighbours", ())) != net.neighbours_of(int(a["id"])):
            return None
    return net


def _classify(topic: str) -> tuple[str, str]:
    """What a channel holds: (kind, MAVLink message name)."""
    parts = topic.split("/")
    if len(parts) == 4 and parts[1] == "mavlink" and parts[2] in ("rx", "tx"):
        return "mavlink_" + parts[2], parts[3]
    return {
        "/agents/state": ("state", ""),
        "/agents/coverage": ("coverage", ""),
        "/mission": ("mission", ""),
        "/ground_truth/plan": ("plan", ""),
        "/ground_truth/targets": ("targets", ""),
        "/events": ("event", ""),
    }.get(topic, ("", ""))


def _decode(log: FlightLog, kind: tuple[str, str], t: int, data: bytes, links: bool) -> None:
    what, msgname = kind
    if what == "state":
        state = AgentState.decode(data)
        agent, wall, status = state.agent_id, state.wall_time_s, state.status
        x, y, z = state.pos_m
        s = log.states.get(agent)
        if s is None:
            s = log.states[agent] = StateSeries()
        s.t_ns.append(t)
        s.x.append(x)
        s.y.append(y)
        s.z.append(z)
        if s.wall_first is None:
            s.wall_first = wall
        s.wall_last = wall
        s.statuses[status] += 1
    elif what == "coverage":
        cov = Coverage.decode(data)
        agent = cov.agent_id
        c = log.coverage.get(agent)
        net = log.network
        nbrs = net.neighbours_of(agent) if net is not None and 1 <= agent <= net.n_agents else ()
        if c is None:
            c = log.coverage[agent] = CoverageSeries(weights=[array("d") for _ in nbrs])
        for slot, j in enumerate(nbrs):
            c.weights[slot].append(cov.weights.get(j, math.nan))
        sp = cov.setpoint_m
        c.t_ns.append(t)
        c.sx.append(sp[0])
        c.sy.append(sp[1])
        c.sz.append(sp[2])
        c.zone_count.append(cov.zone_count)
        c.sent.append(cov.setpoints_sent)
        c.zone_state.append(_STATE_CODES.get(cov.zone_state, -1))
        c.statuses[cov.status] += 1
    elif what.startswith("mavlink_"):
        if not links:
            return
        head = logmessages.decode_mavlink_header(data)
        agent = head.agent_id
        link = log.links.get(agent)
        if link is None:
            link = log.links[agent] = LinkSeries()
        if what == "mavlink_rx":
            link.add_rx(t, (head.system_id, head.component_id), head.seq, msgname)
        else:
            link.tx += 1
            link.tx_types[msgname] += 1
        if msgname == SETPOINT_MSG:
            link.setpoint_t_ns.append(t)
    elif what == "mission":
        log.missions.append((t, Mission.decode(data)))
    elif what == "plan":
        log.plans.append((t, json.loads(data)))
    elif what == "targets":
        doc = logmessages.decode_targets(data)
        pos = np.array([(r.x, r.y, r.z) for r in doc.targets], dtype=float)
        inten = np.array([r.intensity for r in doc.targets], dtype=float)
        log.targets = Targets(pos, inten, name=doc.source)
    elif what == "event":
        event = logmessages.decode_event(data)
        log.events.append((t, event.kind, event.text))


# ------------------------------------------------------------------------ on one time grid


@dataclass(frozen=True)
class Grid:
    """The flight on one time grid from coverage start.

    Attributes:
        t0_ns: coverage start, log time; t_ns: ``(T,)`` log times of the grid.
        flight: the :class:`covernet.simulate.Flight` on the grid (``t_s`` from coverage start).
        rate_hz: samples per second of the grid.
        exact: the grid is the agents' own common sample times (no interpolation).
        missing: agents with no state message at all.
    """

    t0_ns: int
    t_ns: np.ndarray
    flight: Flight
    rate_hz: float
    exact: bool
    missing: tuple[int, ...]


def grid_of(log: FlightLog, t0_ns: int) -> Grid | None:
    """Put every agent's states and coverage on one grid from ``t0_ns`` (None: no states)."""
    n = log.n_agents
    series = {a: s for a, s in log.states.items() if 1 <= a <= n and len(s.t_ns)}
    if not series or n < 1:
        return None
    times = {a: np.frombuffer(s.t_ns, dtype=np.int64) for a, s in series.items()}
    after = {a: t[t >= t0_ns] for a, t in times.items()}
    ref = next(iter(after.values()))
    exact = len(ref) >= 1 and len(series) == n and all(np.array_equal(ref, t) for t in after.values())
    if exact:
        grid = ref.copy()
    else:
        periods = [np.median(np.diff(t)) for t in times.values() if len(t) > 1]
        step = int(max(1, np.median(periods))) if periods else 50_000_000
        end = max(int(t[-1]) for t in times.values())
        if end < t0_ns:
            return None
        step = max(step, (end - t0_ns) // MAX_GRID_SAMPLES + 1)
        grid = np.arange(t0_ns, end + 1, step, dtype=np.int64)
    if len(grid) == 0:
        return None
    t_rel = (grid - t0_ns) / 1e9
    positions = np.empty((len(grid), n, 3))
    missing = []
    for a in range(1, n + 1):
        s = series.get(a)
        if s is None:
            missing.append(a)
            positions[:, a - 1] = (_FAR_M * a, _FAR_M, 0.0)
            continue
        order = np.argsort(times[a], kind="stable")
        pos = s.positions()[order]
        t = times[a][order].astype(float)
        for axis in range(3):
            positions[:, a - 1, axis] = np.interp(grid.astype(float), t, pos[:, axis])
    net = log.network
    k = (net.dim + 1) if net is not None else 3
    first = net.first_follower if net is not None else n + 1
    n_f = max(0, n - first + 1)
    setpoints = positions.copy()
    weights = np.full((len(grid), n_f, k), math.nan)
    counts = np.zeros((len(grid), n_f), dtype=np.int32)
    zstate = np.full((len(grid), n_f), -1, dtype=np.int8)
    for a, c in log.coverage.items():
        if not 1 <= a <= n or not len(c.t_ns):
            continue
        tc = np.frombuffer(c.t_ns, dtype=np.int64)
        order = np.argsort(tc, kind="stable")
        idx = order[np.clip(np.searchsorted(tc[order], grid, side="right") - 1, 0, None)]
        sp = np.column_stack([np.frombuffer(v, dtype=float) for v in (c.sx, c.sy, c.sz)])
        setpoints[:, a - 1] = sp[idx]
        row = a - first
        if 0 <= row < n_f and len(c.weights) == k:
            w = np.column_stack([np.frombuffer(v, dtype=float) for v in c.weights])
            weights[:, row] = w[idx]
            counts[:, row] = np.frombuffer(c.zone_count, dtype=np.int64)[idx]
            zstate[:, row] = np.frombuffer(c.zone_state, dtype=np.int8)[idx]
    rate = 1e9 / float(np.median(np.diff(grid))) if len(grid) > 1 else 0.0
    walls = [(s.wall_first, s.wall_last) for s in series.values() if s.wall_first is not None]
    wall_s = (max(w[1] for w in walls) - min(w[0] for w in walls)) if walls else math.nan
    flight = Flight(t_rel, positions, setpoints, weights, counts, zstate, wall_s if wall_s > 0 else math.nan)
    return Grid(t0_ns, grid, flight, rate, exact, tuple(missing))
