"""``gcs log summary``: judge a recorded flight as ``gcs simulate`` judges a dry run, with the
same code (:func:`gcs.report.flight_section`, :func:`gcs.report.flight_agents`), against the
plan recorded in the log (``/ground_truth/plan``); plus each vehicle's setpoint rate and link
health, and the events. The document is :class:`fleet.flightdocuments.SummaryDocument`."""

from __future__ import annotations

import math
from array import array
from collections import Counter
from typing import Any

import msgspec
import numpy as np

from covernet import metrics
from covernet.planning import Plan
from fleet.codecbase import to_builtins
from fleet.flightdocuments import LOGSUMMARY_FORMAT as SUMMARY_FORMAT
from fleet.flightdocuments import (
    Corruption,
    GridInfo,
    GroundTruth,
    LinkHealth,
    LogAgent,
    LogEvent,
    LogFlight,
    LogFlightWeights,
    LogStats,
    MissionChange,
    SummaryDocument,
)
from fleet.states import BridgeStatus
from gcs import report
from gcs.logmodel import SETPOINT_MSG, CoverageSeries, FlightLog, Grid, grid_of


def summary_document(log: FlightLog) -> SummaryDocument:
    """The ``gcs log summary --json`` document; ``flight`` has the keys of ``gcs simulate``'s."""
    scan = log.scan
    t0, t0_from = log.coverage_start()
    start = scan.first_log_time_ns or 0
    end = scan.last_log_time_ns or start
    plan = log.plan()
    grid = grid_of(log, t0)
    agents = _agent_entries(log, plan)
    flight = LogFlight()
    if grid is not None and plan is not None and log.targets is not None:
        flown = report.flight_section(plan, grid.flight, log.targets, grid.rate_hz)
        agents = report.flight_agents(plan, grid.flight, agents)
        err = np.linalg.norm(grid.flight.positions[-1] - plan.desired_positions, axis=1)
        flight = LogFlight(
            **{
                **msgspec.structs.asdict(flown),
                "weights": LogFlightWeights(**msgspec.structs.asdict(flown.weights)),
            },
            final_max_error_agent=int(np.argmax(err)) + 1,
        )
        werr = metrics.weight_error(grid.flight.weights[-1:], plan.desired_weights)[0]
        if len(werr) and np.isfinite(werr).any():
            flight.weights.final_max_error_agent = int(np.nanargmax(werr)) + plan.network.first_follower
    elif grid is not None:
        flight = _flight_without_plan(grid)
    entries = []
    for entry in agents:
        fields = entry if isinstance(entry, dict) else msgspec.structs.asdict(entry)
        e = LogAgent(**fields, link=_link_entry(log, fields["id"], t0))
        if grid is not None and e.id in grid.missing and e.final_position is not msgspec.UNSET:
            e.final_position = e.final_error_m = e.converged_0p1_s = None
        entries.append(e)
    doc = SummaryDocument(
        format=SUMMARY_FORMAT,
        file=str(log.path),
        complete=scan.complete,
        warning=log.warning,
        corruptions=[
            Corruption(at_byte=c.at_byte, resumed_at_byte=c.resumed_at, reason=c.reason)
            for c in log.scan.corruptions
        ],
        fleet=log.meta.get("fleet"),
        fleet_file=log.meta.get("fleet_file"),
        source=log.meta.get("source"),
        mission=log.mission_info,
        log=LogStats(
            bytes=scan.size_bytes,
            messages=scan.messages,
            channels=len(scan.channels),
            undecodable_messages=log.undecodable,
            start_s=_r(start / 1e9, 6),
            end_s=_r(end / 1e9, 6),
            duration_s=_r((end - start) / 1e9, 6),
            topics=_topic_families(log.topics),
        ),
        coverage_start_s=_r(t0 / 1e9, 6),
        coverage_start_from=t0_from,
        missions=[
            MissionChange(t_s=_r(t / 1e9, 6), version=m.version, phase=m.phase) for t, m in log.missions
        ],
        ground_truth=GroundTruth(plan=plan is not None, targets=log.targets is not None),
        flight=flight,
        agents=entries,
        events=[LogEvent(t_s=_r(t / 1e9, 6), kind=k, text=x) for t, k, x in log.events],
    )
    if grid is not None:
        doc.grid = GridInfo(
            rate_hz=_r(grid.rate_hz, 6),
            samples=len(grid.t_ns),
            exact=grid.exact,
            agents_without_state=list(grid.missing),
        )
    return _finite(doc)


def _finite(doc: Any) -> Any:
    """NaN and inf (unknown values, e.g. the weights of a follower that never reported) to null,
    in place in a Struct."""
    if isinstance(doc, msgspec.Struct):
        for name in doc.__struct_fields__:
            setattr(doc, name, _finite(getattr(doc, name)))
        return doc
    if isinstance(doc, dict):
        return {k: _finite(v) for k, v in doc.items()}
    if isinstance(doc, list | tuple):
        return [_finite(v) for v in doc]
    if isinstance(doc, float) and not math.isfinite(doc):
        return None
    return doc


def _flight_without_plan(grid: Grid) -> LogFlight:
    f = grid.flight
    return LogFlight(
        duration_s=_r(float(f.t_s[-1]), 6),
        rate_hz=_r(grid.rate_hz, 6),
        converged_0p5_s=None,
        converged_0p1_s=None,
        final_max_error_m=None,
        **report.separation_fields(f.t_s, f.positions),
    )


def _agent_entries(log: FlightLog, plan: Plan | None) -> list[Any]:
    """The plan's entries (:func:`gcs.report.agents_section`), or without a plan the recorded
    network's fields: id, role, layer, in-neighbours."""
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


def _link_entry(log: FlightLog, agent: int, t0_ns: int) -> LinkHealth:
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
        out["setpoint_source"] = SETPOINT_MSG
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
    return LinkHealth(**out)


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


def summary_text(summary: SummaryDocument | dict[str, Any]) -> str:
    """The summary for a terminal (of a :func:`summary_document`, or of its JSON read back)."""
    doc = to_builtins(summary) if isinstance(summary, msgspec.Struct) else summary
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
