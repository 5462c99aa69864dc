"""``gcs log``: review a flight log — summary, plots, CSV export, repair.

Every command streams the log once (:class:`gcs.logread.LogScan`), reads live and dry-run logs
the same way, and reads a log cut short by a crash up to its last complete chunk, with a warning
naming what was cut.

The summary judges the flight as ``gcs simulate`` does, with the same code: the agents' states
are put on one time grid from coverage start (their own sample times when they all share them,
as in a dry run; else a uniform grid at the state rate, each agent interpolated linearly), and
:func:`gcs.report.flight_section` and :func:`gcs.report.flight_agents` compute convergence,
separation and weights against the plan recorded in the log (``/ground_truth/plan``), with
the network rebuilt from the log's ``covernet.fleet`` metadata — no fleet file needed.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import sys
from array import array
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from covernet import metrics
from covernet.errors import CovernetError
from covernet.law import STATE_NAMES
from covernet.network import ROLE_FOLLOWER, Network, build_network
from covernet.planning import Plan
from covernet.simulate import Flight
from covernet.targets import Targets
from fleet import logmessages
from fleet.codecs import AgentState, CodecError, Coverage, Mission
from fleet.states import BridgeStatus, MissionPhase
from gcs import logread, plots, report
from gcs.logread import LogError, LogScan
from gcs.offline import PAPER_AGENTS, PAPER_WEIGHTS_AGENT, agent_ids
from gcs.recorder import COVERAGE_START, FLEET_METADATA

SUMMARY_FORMAT = "covernet.logsummary/1"
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
#: The uniform review grid has at most this many samples (its step grows for long flights).
MAX_GRID_SAMPLES = 200_000
#: An agent with no state at all is parked this far out so it cannot set the separation.
_FAR_M = 1.0e7
_STATE_CODES = {name: code for code, name in STATE_NAMES.items()}
_MAV_HEADER = re.compile(rb'^\{"agent_id":(\d+),"system_id":(\d+),"component_id":(\d+),"seq":(\d+),')
_SETPOINT_MSG = "SET_POSITION_TARGET_LOCAL_NED"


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
        m = _MAV_HEADER.match(data)
        if m is not None:
            agent, sysid, comp, seq = (int(g) for g in m.groups())
        else:
            d = json.loads(data)
            agent, sysid, comp, seq = (int(d[k]) for k in ("agent_id", "system_id", "component_id", "seq"))
        link = log.links.get(agent)
        if link is None:
            link = log.links[agent] = LinkSeries()
        if what == "mavlink_rx":
            link.add_rx(t, (sysid, comp), seq, msgname)
        else:
            link.tx += 1
            link.tx_types[msgname] += 1
        if msgname == _SETPOINT_MSG:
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


# ---------------------------------------------------------------------------------- summary


def summary_document(log: FlightLog) -> dict[str, Any]:
    """The ``gcs log summary --json`` document; ``flight`` has the keys of ``gcs simulate``'s."""
    scan = log.scan
    t0, t0_from = log.coverage_start()
    start = scan.first_log_time_ns or 0
    end = scan.last_log_time_ns or start
    plan = log.plan()
    grid = grid_of(log, t0)
    doc: dict[str, Any] = {
        "format": SUMMARY_FORMAT,
        "file": str(log.path),
        "complete": scan.complete,
        "warning": log.warning,
        "corruptions": [
            {"at_byte": c.at_byte, "resumed_at_byte": c.resumed_at, "reason": c.reason}
            for c in log.scan.corruptions
        ],
        "fleet": log.meta.get("fleet"),
        "fleet_file": log.meta.get("fleet_file"),
        "source": log.meta.get("source"),
        "mission": log.mission_info,
        "log": {
            "bytes": scan.size_bytes,
            "messages": scan.messages,
            "channels": len(scan.channels),
            "undecodable_messages": log.undecodable,
            "start_s": _r(start / 1e9, 6),
            "end_s": _r(end / 1e9, 6),
            "duration_s": _r((end - start) / 1e9, 6),
            "topics": _topic_families(log.topics),
        },
        "coverage_start_s": _r(t0 / 1e9, 6),
        "coverage_start_from": t0_from,
        "missions": [
            {"t_s": _r(t / 1e9, 6), "version": m.version, "phase": m.phase} for t, m in log.missions
        ],
        "ground_truth": {"plan": plan is not None, "targets": log.targets is not None},
    }
    agents = _agent_entries(log, plan)
    if grid is not None:
        doc["grid"] = {
            "rate_hz": _r(grid.rate_hz, 6),
            "samples": len(grid.t_ns),
            "exact": grid.exact,
            "agents_without_state": list(grid.missing),
        }
    if grid is not None and plan is not None and log.targets is not None:
        flight = report.flight_section(plan, grid.flight, log.targets, grid.rate_hz)
        report.flight_agents(plan, grid.flight, agents)
        for entry in agents:
            if entry["id"] in grid.missing:
                for key in ("final_position", "final_error_m", "converged_0p1_s"):
                    entry[key] = None
        err = np.linalg.norm(grid.flight.positions[-1] - plan.desired_positions, axis=1)
        flight["final_max_error_agent"] = int(np.argmax(err)) + 1
        werr = metrics.weight_error(grid.flight.weights[-1:], plan.desired_weights)[0]
        if len(werr) and np.isfinite(werr).any():
            flight["weights"]["final_max_error_agent"] = int(np.nanargmax(werr)) + plan.network.first_follower
    elif grid is not None:
        flight = _flight_without_plan(grid)
    else:
        flight = {}
    doc["flight"] = flight
    for entry in agents:
        entry["link"] = _link_entry(log, entry["id"], t0)
    doc["agents"] = agents
    doc["events"] = [{"t_s": _r(t / 1e9, 6), "kind": k, "text": x} for t, k, x in log.events]
    return _finite(doc)


def _finite(doc: Any) -> Any:
    """NaN and inf (unknown values, e.g. the weights of a follower that never reported) to null."""
    if isinstance(doc, dict):
        return {k: _finite(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_finite(v) for v in doc]
    if isinstance(doc, float) and not math.isfinite(doc):
        return None
    return doc


def _flight_without_plan(grid: Grid) -> dict[str, Any]:
    f = grid.flight
    sep = metrics.min_separation(f.t_s, f.positions)
    sep_h = metrics.min_separation(f.t_s, f.positions, horizontal=True)
    return {
        "duration_s": _r(float(f.t_s[-1]), 6),
        "rate_hz": _r(grid.rate_hz, 6),
        "converged_0p5_s": None,
        "converged_0p1_s": None,
        "final_max_error_m": None,
        "min_separation_m": _r(sep.distance_m),
        "min_separation": {"t_s": _r(sep.t_s, 6), "agents": [sep.agent_a, sep.agent_b]},
        "min_horizontal_separation_m": _r(sep_h.distance_m),
    }


def _agent_entries(log: FlightLog, plan: Plan | None) -> list[dict[str, Any]]:
    if plan is not None:
        return report.agents_section(plan)
    out = []
    for a in log.meta.get("network", []):
        out.append(
            {
                "id": int(a["id"]),
                "role": a.get("role"),
                "layer": int(a.get("layer", 0)),
                "in_neighbours": sorted(a.get("in_neighbours", [])),
            }
        )
    return out


def _link_entry(log: FlightLog, agent: int, t0_ns: int) -> dict[str, Any]:
    """Setpoint rate and link health of one vehicle, from coverage start to the log's end."""
    link = log.links.get(agent)
    st = log.states.get(agent)
    cov = log.coverage.get(agent)

    def rate(t: array | None) -> float | None:
        """Messages per second from coverage start: intervals over the time they span."""
        if t is None:
            return None
        arr = np.sort(np.frombuffer(t, dtype=np.int64))
        arr = arr[arr >= t0_ns]
        if len(arr) < 2 or arr[-1] == arr[0]:
            return None
        return _r((len(arr) - 1) / ((arr[-1] - arr[0]) / 1e9), 3)

    out: dict[str, Any] = {
        "state_rate_hz": rate(st.t_ns if st else None),
        "coverage_rate_hz": rate(cov.t_ns if cov else None),
    }
    sent_rate = _sent_rate(cov, t0_ns) if cov is not None else None
    if link is not None and len(link.setpoint_t_ns):
        out["setpoint_rate_hz"] = rate(link.setpoint_t_ns)
        out["setpoint_source"] = _SETPOINT_MSG
    elif sent_rate is not None:
        out["setpoint_rate_hz"] = sent_rate
        out["setpoint_source"] = "coverage.sent"
    else:
        out["setpoint_rate_hz"] = out["coverage_rate_hz"]
        out["setpoint_source"] = "coverage" if cov else None
    statuses = (st.statuses if st else Counter()) + (cov.statuses if cov else Counter())
    out["link_lost_reports"] = statuses.get(BridgeStatus.LINK_LOST, 0)
    if st is not None and len(st.t_ns) > 1:
        out["longest_state_gap_s"] = _r(float(np.diff(np.frombuffer(st.t_ns, dtype=np.int64)).max()) / 1e9, 6)
    if link is not None:
        seen = link.rx + link.seq_gaps
        # a sender whose sequence number never advances cannot show its losses
        numbered = link.rx < 10 or link.duplicates < 0.5 * (link.rx - 1)
        span_s = (link.last_ns - link.first_ns) / 1e9 if link.first_ns is not None and link.last_ns else 0.0
        out.update(
            {
                "mavlink_rx": link.rx,
                "mavlink_tx": link.tx,
                "mavlink_rx_rate_hz": _r((link.rx - 1) / span_s, 3) if span_s > 0 else None,
                "mavlink_seq_gaps": link.seq_gaps,
                "mavlink_seq_duplicates": link.duplicates,
                "mavlink_loss_fraction": _r(link.seq_gaps / seen, 6) if seen and numbered else None,
                "mavlink_longest_silence_s": _r(link.longest_silence_ns / 1e9, 6),
                "mavlink_last_rx_s": None if link.last_ns is None else _r(link.last_ns / 1e9, 6),
            }
        )
    return out


def _sent_rate(cov: CoverageSeries, t0_ns: int) -> float | None:
    """Setpoints per second from the bridge's own count of setpoints sent (``sent``)."""
    t = np.frombuffer(cov.t_ns, dtype=np.int64)
    n = np.frombuffer(cov.sent, dtype=np.int64)
    keep = (t >= t0_ns) & (n > 0)
    t, n = t[keep], n[keep]
    if len(t) < 2:
        return None
    order = np.argsort(t, kind="stable")
    t, n = t[order], n[order]
    if t[-1] == t[0] or n[-1] < n[0]:
        return None  # a restarted bridge counts from zero again: no single rate
    return _r(float(n[-1] - n[0]) / ((t[-1] - t[0]) / 1e9), 3)


def _topic_families(topics: Counter) -> dict[str, int]:
    out: Counter = Counter()
    for topic, n in topics.items():
        parts = topic.split("/")
        if len(parts) == 3 and parts[1] == "location":
            key = "/location/*"
        elif len(parts) == 4 and parts[1] == "mavlink":
            key = f"/mavlink/{parts[2]}/*"
        else:
            key = topic
        out[key] += n
    return dict(sorted(out.items()))


def _r(value: float | None, digits: int = 9) -> float | None:
    if value is None or not np.isfinite(value):
        return None
    return round(float(value), digits)


def summary_text(doc: dict[str, Any]) -> str:
    """The summary for a terminal."""
    lines = []
    lg = doc["log"]
    m = doc["mission"]
    state = "complete" if doc["complete"] else "INCOMPLETE (no summary section)"
    lines.append(
        f"{doc['file']}: fleet {doc['fleet']} ({doc['source']}), {m.get('n_agents')} agents, "
        f"{m.get('layers')} layer(s); log {lg['start_s']:.2f}..{lg['end_s']:.2f} s, {lg['messages']} messages, "
        f"{lg['bytes'] / 1e6:.2f} MB, {state}"
    )
    lines.append(f"coverage from t = {doc['coverage_start_s']:.3f} s ({doc['coverage_start_from']})")
    f = doc["flight"]
    if f:
        lines.append(
            f"flight {f.get('duration_s', 0):.2f} s: converged to 0.5 m at {_fmt_s(f.get('converged_0p5_s'))}, "
            f"to 0.1 m at {_fmt_s(f.get('converged_0p1_s'))}; final max error "
            f"{_fmt_m(f.get('final_max_error_m'))}"
            + (f" (agent {f['final_max_error_agent']})" if f.get("final_max_error_agent") else "")
        )
        sep = f.get("min_separation") or {}
        if f.get("min_separation_m") is not None:
            lines.append(
                f"min separation {f['min_separation_m']:.3f} m between agents {sep['agents'][0]} and "
                f"{sep['agents'][1]} at {sep['t_s']:.2f} s after coverage start"
            )
        w = f.get("weights")
        if w:
            lines.append(
                f"weights: final max error to desired {_fmt_num(w.get('final_max_error_to_desired'))}"
                + (f" (agent {w['final_max_error_agent']})" if w.get("final_max_error_agent") else "")
                + f"; smallest final weight {_fmt_num(w.get('final_min'))}; all positive: {w.get('all_positive')}"
            )
    else:
        lines.append("no agent state in the log: no flight metrics")
    if not doc["ground_truth"]["plan"]:
        lines.append("no plan in the log: errors to the plan are not known")
    lines.append("")
    lines.append(
        f"{'agent':>5} {'role':<8} {'final err m':>11} {'0.1 m at s':>10} {'w err':>8} {'sp Hz':>6} "
        f"{'mav rx':>7} {'loss':>6} {'silence s':>9}"
    )
    for a in doc["agents"]:
        ln = a.get("link", {})
        lines.append(
            f"{a['id']:>5} {a['role']:<8} {_fmt_num(a.get('final_error_m')):>11} "
            f"{_fmt_num(a.get('converged_0p1_s')):>10} {_fmt_num(a.get('final_weight_error')):>8} "
            f"{_fmt_num(ln.get('setpoint_rate_hz'), 1):>6} {ln.get('mavlink_rx', '-')!s:>7} "
            f"{_fmt_pct(ln.get('mavlink_loss_fraction')):>6} {_fmt_num(ln.get('mavlink_longest_silence_s'), 2):>9}"
        )
    ev = doc["events"]
    if ev:
        lines.append("")
        lines.append(f"events ({len(ev)}):")
        for e in ev[:40]:
            lines.append(f"  {e['t_s']:10.3f} s  {e['kind']}: {e['text']}")
        if len(ev) > 40:
            lines.append(f"  ... {len(ev) - 40} more (see --json)")
    return "\n".join(lines)


def _fmt_s(v: float | None) -> str:
    return "never" if v is None else f"{v:.2f} s"


def _fmt_m(v: float | None) -> str:
    return "unknown" if v is None else f"{v:.4g} m"


def _fmt_num(v: float | None, digits: int = 4) -> str:
    return "-" if v is None else f"{v:.{digits}g}" if digits > 2 else f"{v:.{digits}f}"


def _fmt_pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f}%"


# ------------------------------------------------------------------------------------ plots


def write_plots(
    log: FlightLog, out: Path, agents: list[int] | None = None, weights_agent: int | None = None
) -> list[Path]:
    """The figures of ``gcs simulate --plot`` from a log: map, error, positions, weights."""
    plan = log.plan()
    net = log.network
    if plan is None or net is None:
        raise LogError(f"{log.path}: no plan in the log: nothing to draw the flight against")
    t0, _ = log.coverage_start()
    grid = grid_of(log, t0)
    if grid is None:
        raise LogError(f"{log.path}: no agent state after coverage start: no flight to draw")
    flight = grid.flight
    n = net.n_agents
    bad = [a for a in (agents or []) if not 1 <= a <= n]
    if bad:
        raise LogError(f"--agents: agent {bad[0]} is not in this fleet (1..{n})")
    last = net.follower_ids[net.layer[net.first_follower :] == net.n_layers]
    chosen = agents or [a for a in PAPER_AGENTS if a <= n] or [int(a) for a in last[:3]]
    if weights_agent is not None and not 1 <= weights_agent <= n:
        raise LogError(f"--weights: agent {weights_agent} is not in this fleet (1..{n})")
    w_agent = weights_agent or (
        PAPER_WEIGHTS_AGENT
        if PAPER_WEIGHTS_AGENT <= n and net.role(PAPER_WEIGHTS_AGENT) == ROLE_FOLLOWER
        else int(last[0])
    )
    if net.role(w_agent) != ROLE_FOLLOWER:
        raise LogError(f"--weights: agent {w_agent} is a leader; leaders have no weights")
    dim = net.dim
    boundary = (
        np.array(log.mission_info["boundary"], dtype=float)[:, :2]
        if dim == 2
        else net.leader_positions[:-1, :2]
    )
    targets = log.targets
    t_xy = targets.positions[:, :2] if targets is not None else np.zeros((0, 2))
    inten = targets.intensity if targets is not None else np.zeros(0)
    keep = np.ones(n, dtype=bool)
    keep[[a - 1 for a in grid.missing]] = False
    err = np.linalg.norm(flight.positions - plan.desired_positions[None], axis=-1)
    row = w_agent - net.first_follower
    return [
        plots.map_figure(
            out / "map.png",
            boundary,
            t_xy,
            inten,
            plan.desired_zones()[..., :2],
            plan.desired_positions[:, :2],
            net.n_boundary + 1,
            flight.positions[:, keep, :2],
            title=f"{log.meta.get('fleet')}: {n} agents ({log.meta.get('source')} log)",
        ),
        plots.error_figure(out / "error.png", flight.t_s, err[:, keep], net.layer[1:][keep]),
        plots.positions_figure(
            out / "positions.png",
            flight.t_s,
            flight.positions,
            plan.desired_positions,
            chosen,
            flight.setpoints,
        ),
        plots.weights_figure(
            out / "weights.png",
            flight.t_s,
            flight.weights[:, row],
            plan.desired_weights[row],
            net.neighbours_of(w_agent),
            w_agent,
        ),
    ]


# ----------------------------------------------------------------------------------- export


def flatten(doc: Any, prefix: str = "") -> dict[str, Any]:
    """Nested JSON to ``{"a.b.0": value}`` columns (lists by index)."""
    out: dict[str, Any] = {}
    stack: list[tuple[str, Any]] = [(prefix, doc)]
    while stack:
        key, value = stack.pop()
        if isinstance(value, dict):
            if not value and key:
                out[key] = ""
            for k, v in reversed(list(value.items())):
                stack.append((f"{key}.{k}" if key else str(k), v))
        elif isinstance(value, list):
            if not value and key:
                out[key] = ""
            for i in range(len(value) - 1, -1, -1):
                stack.append((f"{key}.{i}" if key else str(i), value[i]))
        else:
            out[key] = value
    return out


def csv_name(topic: str) -> str:
    """``/mavlink/rx/HEARTBEAT`` -> ``mavlink.rx.HEARTBEAT.csv``."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", ".", topic.strip("/")) or "root"
    return name + ".csv"


class _CsvSink:
    """One channel's CSV: columns from its first row; a later row with new columns makes the
    file be rewritten with the wider header at the end."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.handle = open(path, "w", newline="", encoding="utf-8")  # closed in close()
        self.columns: list[str] | None = None
        self.known: set[str] = set()
        self.widened = False
        self.writer = csv.writer(self.handle)
        self.rows = 0

    def write(self, row: dict[str, Any]) -> None:
        if self.columns is None:
            self.columns = list(row)
            self.known = set(self.columns)
            self.writer.writerow(self.columns)
        extra = [k for k in row if k not in self.known]
        if extra:
            self.columns.extend(extra)
            self.known.update(extra)
            self.widened = True
        self.writer.writerow([_cell(row.get(c, "")) for c in self.columns])
        self.rows += 1

    def close(self) -> None:
        self.handle.close()
        if not self.widened or self.columns is None:
            return
        tmp = self.path.with_suffix(".csv.tmp")
        with (
            open(self.path, newline="", encoding="utf-8") as src,
            open(tmp, "w", newline="", encoding="utf-8") as dst,
        ):
            reader = csv.reader(src)
            next(reader, None)
            w = csv.writer(dst)
            w.writerow(self.columns)
            width = len(self.columns)
            for r in reader:
                w.writerow(r + [""] * (width - len(r)))
        os.replace(tmp, self.path)


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return value


def export_csv(path: str | Path, out: Path, scene: bool = False, progress: bool = False) -> dict[str, int]:
    """One CSV per channel (``log_time_ns`` first, then the message's flattened fields; channels
    with a ``csv_rows`` metadata field get one row per element of that list). The ``/scene/*``
    channels (Foxglove drawings of data that other channels carry) only with ``scene``.

    Returns:
        Rows written per file name.
    """
    scan = LogScan(Path(path), progress=progress)
    scan.check()
    out.mkdir(parents=True, exist_ok=True)
    sinks: dict[int, _CsvSink | None] = {}
    rows_field: dict[int, str | None] = {}
    try:
        for entry in scan:
            sink = sinks.get(entry.channel_id, ...)
            if sink is ...:
                ch = scan.channels[entry.channel_id]
                skip = ch.topic.startswith("/scene/") and not scene
                sink = None if skip else _CsvSink(out / csv_name(ch.topic))
                sinks[entry.channel_id] = sink
                rows_field[entry.channel_id] = ch.metadata.get("csv_rows")
            if sink is None:
                continue
            try:
                doc = json.loads(entry.data)
            except (UnicodeDecodeError, json.JSONDecodeError):
                doc = {"raw": entry.data.hex()}
            split = rows_field[entry.channel_id]
            if split and isinstance(doc, dict) and isinstance(doc.get(split), list):
                items = doc.pop(split)
                common = flatten(doc)
                for item in items:
                    sink.write({"log_time_ns": entry.log_time_ns, **common, **flatten(item, split)})
            else:
                sink.write({"log_time_ns": entry.log_time_ns, **flatten(doc)})
    finally:
        for sink in sinks.values():
            if sink is not None:
                sink.close()
    return {s.path.name: s.rows for s in sinks.values() if s is not None}


# -------------------------------------------------------------------------------------- CLI


def _guarded(func: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """One line and exit 2 on a bad input, 1 on a failure to write; never a traceback for those."""

    def run(args: argparse.Namespace) -> int:
        name = f"gcs log {args.log_command}"
        try:
            return func(args)
        except LogError as exc:
            print(f"{name}: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except OSError as exc:
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            print(f"{name}: error: {where}{exc.strerror or exc}", file=sys.stderr)
            return EXIT_FAILED

    return run


def _warn(log: FlightLog) -> None:
    if log.warning is not None:
        print(log.warning, file=sys.stderr)


def cmd_summary(args: argparse.Namespace) -> int:
    log = load(args.file, progress=not args.quiet)
    _warn(log)
    doc = summary_document(log)
    if args.out is not None:
        report.write_json(doc, args.out)
    if args.json:
        json.dump(doc, sys.stdout, indent=1, allow_nan=False)
        sys.stdout.write("\n")
    elif not args.quiet or args.out is None:
        print(summary_text(doc))
    return EXIT_OK


def cmd_plot(args: argparse.Namespace) -> int:
    log = load(args.file, progress=not args.quiet, links=False)
    _warn(log)
    written = write_plots(log, args.out, args.agents, args.weights)
    if not args.quiet:
        print(f"figures: {', '.join(str(p) for p in written)}", file=sys.stderr)
    return EXIT_OK


def cmd_export(args: argparse.Namespace) -> int:
    scan_rows = export_csv(args.file, args.csv, scene=args.scene, progress=not args.quiet)
    if not args.quiet:
        total = sum(scan_rows.values())
        print(f"{len(scan_rows)} CSV file(s), {total} rows -> {args.csv}", file=sys.stderr)
    return EXIT_OK


def cmd_repair(args: argparse.Namespace) -> int:
    src: Path = args.file
    dst: Path = args.out or src.with_name(src.name.removesuffix(".mcap") + ".repaired.mcap")
    result = logread.repair(src, dst, progress=not args.quiet)
    if result["warning"]:
        print(result["warning"], file=sys.stderr)
    if not args.quiet:
        what = "complete log rewritten" if result["complete"] else "repaired"
        print(f"{what}: {result['messages']} messages -> {dst}", file=sys.stderr)
    return EXIT_OK


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``gcs log`` and its subcommands to the ``gcs`` parser."""
    p = sub.add_parser(
        "log",
        help="review a flight log (MCAP): summary, plot, export, repair",
        description=(
            "Review a flight log written by gcs run/up --record or gcs simulate --record. Every command streams "
            "the file, works the same on live and dry-run logs, and reads a log cut short by a crash up to its "
            "last complete chunk (with a warning naming what was cut)."
        ),
    )
    logsub = p.add_subparsers(dest="log_command", metavar="LOGCOMMAND", required=True)

    s = logsub.add_parser(
        "summary",
        help="mission, convergence, separation, weights, links and events",
        description=(
            "Summarize a flight: mission, duration, each agent's final error to the plan, time to 0.5 m and "
            "0.1 m from coverage start, minimum separation (when, between whom), weight convergence, setpoint "
            "rate and link loss per vehicle, events. Times are seconds of simulation clock."
        ),
    )
    s.add_argument("file", type=Path, metavar="FILE", help="the flight log (.mcap)")
    s.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    s.add_argument("--out", type=Path, default=None, metavar="JSON", help="also write the JSON summary here")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    s.set_defaults(func=_guarded(cmd_summary))

    pl = logsub.add_parser(
        "plot",
        help="PNG figures in the style of the paper",
        description=(
            "Write map.png (targets, desired zones, desired and flown positions), error.png (the fleet's error "
            "envelope to the plan), positions.png (x and y of actual and desired positions, as the paper's "
            "Fig. 6) and weights.png (one follower's weights against their desired values, as Fig. 7)."
        ),
    )
    pl.add_argument("file", type=Path, metavar="FILE", help="the flight log (.mcap)")
    pl.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the PNG files")
    pl.add_argument(
        "--agents",
        type=agent_ids,
        default=None,
        metavar="IDS",
        help="agents of positions.png (default 13,45,51)",
    )
    pl.add_argument(
        "--weights", type=int, default=None, metavar="ID", help="follower of weights.png (default 41)"
    )
    pl.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    pl.set_defaults(func=_guarded(cmd_plot))

    e = logsub.add_parser(
        "export",
        help="one CSV file per channel",
        description=(
            "Write one CSV per channel: log_time_ns first, then the message's fields flattened (a.b.0); the plan, "
            "the targets and the frame transforms get one row per agent, target or transform. The /scene/* "
            "channels (drawings for Foxglove) are left out unless --scene."
        ),
    )
    e.add_argument("file", type=Path, metavar="FILE", help="the flight log (.mcap)")
    e.add_argument("--csv", type=Path, required=True, metavar="DIR", help="folder for the CSV files")
    e.add_argument("--scene", action="store_true", help="export the /scene/* channels too")
    e.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    e.set_defaults(func=_guarded(cmd_export))

    r = logsub.add_parser(
        "repair",
        help="rewrite a log cut short by a crash as a complete, indexed file",
        description=(
            "Read everything recoverable from a log (a crash or kill leaves it without its summary and index) "
            "and write it as a complete, indexed MCAP file. The input is never replaced."
        ),
    )
    r.add_argument("file", type=Path, metavar="FILE", help="the flight log (.mcap)")
    r.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="FIXED",
        help="the repaired file (default FILE.repaired.mcap)",
    )
    r.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    r.set_defaults(func=_guarded(cmd_repair))
