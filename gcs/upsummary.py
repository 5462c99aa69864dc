"""The summary of a ``gcs up`` flight: what the sitl and bridges reported on exit, the
``covernet.up/1`` document (``gcs up --json``, :class:`fleet.flightdocuments.UpDocument`) and
its text on stderr.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np
from msgspec import UNSET

from covernet.planning import Plan
from covernet.targets import Targets
from fleet import processreports
from fleet.codecbase import to_builtins
from fleet.documents import Approach
from fleet.fleetfile import Fleet
from fleet.flightdocuments import (
    UP_FORMAT,
    BrakingReport,
    BridgeTotals,
    GcsEvent,
    ProcessReports,
    ProcessUsage,
    Resources,
    UpAgent,
    UpDocument,
    UpFlight,
)
from gcs import report
from gcs.braking import braking_warnings
from gcs.console import num

if TYPE_CHECKING:
    from gcs.daemon import GroundStation


def _stats_file(path: Path, decode):
    """A child's ``--stats-json`` file decoded, or None (absent, or not what it should hold: said
    on stderr, and the summary goes on without it)."""
    if not path.is_file():
        return None
    try:
        return decode(path.read_bytes())
    except (OSError, msgspec.MsgspecError) as exc:
        print(f"gcs up: {path.name} left out of the summary: {exc}", file=sys.stderr)
        return None


def stats_files(work: Path) -> ProcessReports:
    """What the sitl and the bridges reported on exit (their ``--stats-json`` files in ``work``).

    Returns:
        ``sitl``: the sitl's own file; ``bridges``: the bridges' figures summed up (setpoint
        rates in Hz, misses in %, latency and reaction in ms, counts). Either is absent
        (``UNSET``) when nothing reported it; a file that cannot be read is left out and said.
    """
    out = ProcessReports()
    sitl = _stats_file(work / "sitl.json", processreports.decode_sitl)
    if sitl is not None:
        out.sitl = sitl
    bridges: list[processreports.BridgeReport] = []
    for path in sorted(work.glob("bridge*.json")):
        doc = _stats_file(path, processreports.decode_bridges)
        if doc is not None:
            bridges.extend(doc.bridges)
    if bridges:
        lat = np.concatenate(
            [np.asarray(b.latency_ms, dtype=float) for b in bridges if b.latency_ms] or [np.zeros(0)]
        )
        react = np.concatenate([np.asarray(b.reaction_ms, dtype=float) for b in bridges] or [np.zeros(0)])
        rates = [b.setpoints / b.active_wall_s for b in bridges if b.active_wall_s > 0]
        sent, due = sum(b.setpoints for b in bridges), sum(b.due for b in bridges)
        out.bridges = BridgeTotals(
            reported=len(bridges),
            setpoint_rate_hz_min=round(min(rates), 3) if rates else None,
            setpoint_rate_hz_median=round(float(np.median(rates)), 3) if rates else None,
            setpoints=sent,
            due=due,
            missed_pct=round(100.0 * max(0, due - sent) / due, 3) if due else None,
            latency_ms_p50=round(float(np.percentile(lat, 50)), 3) if len(lat) else None,
            latency_ms_p99=round(float(np.percentile(lat, 99)), 3) if len(lat) else None,
            reaction_ms_p50=round(float(np.percentile(react, 50)), 3) if len(react) else None,
            reaction_ms_p99=round(float(np.percentile(react, 99)), 3) if len(react) else None,
            decisions=sum(b.decisions for b in bridges),
            sensor_queries=sum(b.queries for b in bridges),
            stale_holds=sum(b.stale_events for b in bridges),
            separation_acts=sum(b.separation_acts for b in bridges),
            nearby_stale=sum(b.nearby_stale for b in bridges),
        )
    return out


def up_document(
    gs: GroundStation, resources: dict, wall_s: float, reason: str, stats: ProcessReports
) -> UpDocument:
    """The ``covernet.up/1`` summary of a flight (the shape of ``gcs simulate``'s file).

    Args:
        gs: the ground station that flew it.
        resources: by process kind, the supervisor's CPU seconds and peak RSS (MB); an entry
            ``_coverage_cores`` (cores while covering) is taken out of it.
        wall_s: the command's wall time, s.
        reason: why the flight ended.
        stats: :func:`stats_files` of the flight.
    """
    return flight_summary(
        gs.fleet,
        gs.plan,
        gs.targets,
        gs.vehicles.positions(),
        gs.flight_metrics(),
        gs.events,
        gs.coverage_start_sim_s,
        resources,
        wall_s,
        reason,
        stats,
    )


def flight_summary(
    fleet: Fleet,
    plan: Plan,
    targets: Targets,
    positions: np.ndarray,
    flight: dict[str, Any],
    events: Sequence[dict[str, Any]],
    coverage_start_sim_s: float | None,
    resources: dict,
    wall_s: float,
    reason: str,
    stats: ProcessReports,
) -> UpDocument:
    """:func:`up_document` from what the ground station knows at the end of a flight.

    Args:
        positions: the vehicles' last positions, shape (n, 3), map frame (NaN: never seen).
        flight: :meth:`gcs.convergence.Convergence.metrics` of the flight ({} before coverage).
        events: the ground station's events (``t_s``, ``wall``, ``kind``, ``text``).
        coverage_start_sim_s: when coverage started, simulated s (None: it never did).
        The others as :func:`up_document`'s.
    """
    agents = []
    for entry in report.agents_section(plan):
        p = positions[entry.id - 1]
        final = None if np.isnan(p).any() else [round(float(c), 6) for c in p]
        agents.append(UpAgent(**msgspec.structs.asdict(entry), final_position=final))
    coverage_cores = resources.pop("_coverage_cores", None)
    truth = stats.sitl if stats.sitl is not UNSET else None
    flight = dict(flight)
    if flight and truth is not None and truth.min_separation_m is not None:
        # the simulation knows the truth: report it, and what the gcs saw next to it
        start = coverage_start_sim_s or 0.0
        flight["min_separation_observed_m"] = flight["min_separation_m"]
        flight["min_separation_observed"] = flight["min_separation"]
        flight["min_separation_m"] = flight["min_horizontal_separation_m"] = truth.min_separation_m
        flight["min_separation"] = Approach(
            t_s=round((truth.min_separation_t_s or 0.0) - start, 3),
            agents=truth.min_separation_agents,
            source="sitl: horizontal, airborne vehicles at one altitude, every physics step, whole flight",
        )
    if flight.get("braking") is not None:
        flight["braking"] = BrakingReport(**flight["braking"])
    total_cpu = round(sum(r["cpu_s"] for r in resources.values()), 2)
    return UpDocument(
        format=UP_FORMAT,
        fleet=fleet.name,
        fleet_file=str(fleet.path),
        outcome=reason,
        mission=report.mission_section(fleet),
        plan=report.plan_section(plan, targets, 0.0),
        agents=agents,
        flight=UpFlight(**flight),
        events=[GcsEvent(**e) for e in events],
        processes=stats,
        resources=Resources(
            by_kind={kind: ProcessUsage(**r) for kind, r in resources.items()},
            total_cpu_s=total_cpu,
            wall_s=round(wall_s, 2),
            mean_cores=round(total_cpu / wall_s, 3) if wall_s > 0 else None,
            coverage_cores=coverage_cores,
        ),
    )


def _at(value: float | None) -> str:
    return "not reached" if value is None else f"at {value:.3f} s"


def print_summary(up: UpDocument) -> None:
    """The summary of an :func:`up_document` on stderr: warnings, convergence, separation,
    resources, setpoint rates and the sitl's pace."""
    doc = to_builtins(up)  # as its file reads: keys absent where the flight had none
    f = doc["flight"]
    r = doc["resources"]
    lines = ["", "summary"]
    lines += [
        f"  {note}"
        for note in report.plan_notes(up.plan, up.agents, up.mission)
        if note.startswith("WARNING")
    ]
    if f and f.get("braking"):
        lines += [f"  WARNING: {line}" for line in braking_warnings(f["braking"])]
    rows: list[tuple[str, str]] = []
    if f:
        sep = f.get("min_separation", {})
        pair = sep.get("agents") or ["-", "-"]
        seen = (
            f"; as the gcs saw it {num(f['min_separation_observed_m'])} m"
            if f.get("min_separation_observed_m") is not None
            else " (as the gcs saw it: the sitl reported no ground truth)"
        )
        rows += [
            (
                "converged",
                f"to 0.5 m of the plan {_at(f.get('converged_0p5_s'))}, to 0.1 m {_at(f.get('converged_0p1_s'))} "
                "(from coverage start)",
            ),
            ("final error", f"{num(f.get('final_max_error_m'))} m, the worst agent's, to its plan"),
            (
                "separation",
                f"{num(f.get('min_separation_m'))} m at the closest (agents {pair[0]} and {pair[-1]} at "
                f"{num(sep.get('t_s'))} s){seen}",
            ),
        ]
        if (f.get("largest_view_gap_s") or 0.0) > 1.0:
            rows.append(
                (
                    "view gap",
                    f"{num(f['largest_view_gap_s'])} s in the gcs's view of the fleet (starved of CPU or lost "
                    "links): its settle times are that uncertain",
                )
            )
    b = doc.get("processes", {}).get("bridges")
    if b:
        rows += [
            (
                "setpoints",
                f"median {b['setpoint_rate_hz_median']} Hz per vehicle (min {b['setpoint_rate_hz_min']}), "
                f"{b['missed_pct']} % of ticks missed",
            ),
            (
                "latency",
                f"neighbour state -> setpoint p50 {b['latency_ms_p50']} ms, p99 {b['latency_ms_p99']} ms from "
                f"publication (p50 {b['reaction_ms_p50']} ms, p99 {b['reaction_ms_p99']} ms from arrival)",
            ),
        ]
    sitl = doc.get("processes", {}).get("sitl")
    if sitl:
        rows.append(
            ("sitl", f"{sitl['real_time_factor']}x real time over the run, {sitl['overruns']} overruns")
        )
    lines += [f"  {key:<12} {value}" for key, value in rows]
    lines += ["", f"  {'process':<13} {'count':>5} {'CPU s':>9} {'peak RSS each':>14} {'in all':>9}"]
    for kind, e in r["by_kind"].items():
        lines.append(
            f"  {kind:<13} {e['processes']:>5} {e['cpu_s']:>9.1f} {e['peak_rss_mb_max']:>11.0f} MB "
            f"{e['peak_rss_mb_total']:>6.0f} MB"
        )
    lines.append(
        f"  {'all':<13} {sum(e['processes'] for e in r['by_kind'].values()):>5} {r['total_cpu_s']:>9.1f} "
        f"{'':>14} {'':>9}  over {r['wall_s']} s: {r['mean_cores']} cores on average, "
        f"{r['coverage_cores']} while covering (from 5 s into coverage)"
    )
    print("\n".join(lines), file=sys.stderr)
