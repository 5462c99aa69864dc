"""Issue 18's table: every performance figure it names, with the figure when it was filed, this
run's, and the goal, from whatever parts of ``bench/run`` ran (a part left out shows "–")."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

#: The default mission's size, and the largest dry run the issue names.
DEFAULT_AGENTS = 57
HUGE_AGENTS = 13_125


def _get(doc: Any, *path: Any) -> Any:
    for key in path:
        if not isinstance(doc, dict) or key not in doc:
            return None
        doc = doc[key]
    return doc


def _live_default(results: dict) -> dict | None:
    """The live run of the default mission (57 agents) in ``results["live"]``."""
    runs = results.get("live") or {}
    return next((r for r in runs.values() if isinstance(r, dict) and r.get("agents") == DEFAULT_AGENTS), None)


def _large(results: dict, agents: int) -> dict | None:
    runs = results.get("large") or {}
    return next((r for r in runs.values() if isinstance(r, dict) and r.get("agents") == agents), None)


def cpu_per_agent_second(run: dict | None) -> float | None:
    """All processes' CPU seconds over agents × simulated seconds flown (the run's wall time ×
    the sitl's real-time factor)."""
    cpu, wall = _get(run, "resources", "total_cpu_s"), _get(run, "resources", "wall_s")
    rtf, agents = _get(run, "sitl", "real_time_factor"), _get(run, "agents")
    if None in (cpu, wall, rtf, agents) or not (wall and rtf and agents):
        return None
    return cpu / (agents * wall * rtf)


def _simulate(results: dict, agents: int) -> dict | None:
    return next((r for r in results.get("simulate") or [] if r.get("agents") == agents), None)


def _sitl_per_core(results: dict) -> float | None:
    sizes = _get(results, "sitl", "sizes") or []
    row = next((s for s in sizes if s.get("vehicles") == 489), None) or (sizes[-1] if sizes else None)
    return None if row is None else row.get("vehicles_per_core_real_time")


def _bridge_row(results: dict) -> dict | None:
    table = _get(results, "bridge", "table") or []
    return next((r for r in table if r.get("bridges") == 1 and r.get("solver") == "closed"), None)


def _mavproxy_ratio(results: dict) -> float | None:
    gcs = _get(results, "mavproxy", "gcs", "cpu_ms_per_vehicle_s")
    theirs = _get(results, "mavproxy", "mavproxy", "cpu_ms_per_vehicle_s")
    return None if gcs is None or not theirs else gcs / theirs


def _fmt(value: float | None, fmt: str) -> str:
    return "–" if value is None else fmt.format(value)


#: (what, when filed, goal, this run's figure from the results, pass test)
Row = tuple[str, str, str, Callable[[dict], str], Callable[[dict], bool | None]]


def _both(a: Any, b: Any, test: Callable[[Any, Any], bool]) -> bool | None:
    return None if a is None or b is None else test(a, b)


ROWS: list[Row] = [
    (
        "default live mission (`gcs up`), all processes while covering",
        "1.75 cores",
        "≤ 1.2 cores",
        lambda r: _fmt(_get(_live_default(r), "resources", "coverage_cores"), "{:.2f} cores"),
        lambda r: _both(_get(_live_default(r), "resources", "coverage_cores"), 1.2, lambda a, b: a <= b),
    ),
    (
        "its setpoints: median rate, ticks missed",
        "19.9 Hz, 0.86 %",
        "≥ 19.8 Hz, ≤ 0.5 %",
        lambda r: (
            f"{_fmt(_get(_live_default(r), 'bridges', 'setpoint_rate_hz_median'), '{:.1f} Hz')}, "
            f"{_fmt(_get(_live_default(r), 'bridges', 'missed_pct'), '{:.2f} %')}"
        ),
        lambda r: _both(
            _get(_live_default(r), "bridges", "setpoint_rate_hz_median"),
            _get(_live_default(r), "bridges", "missed_pct"),
            lambda hz, missed: hz >= 19.8 and missed <= 0.5,
        ),
    ),
    (
        "its neighbour state → setpoint latency, p99 from publication",
        "71 ms",
        "≤ 25 ms",
        lambda r: _fmt(_get(_live_default(r), "bridges", "latency_ms_p99"), "{:.0f} ms"),
        lambda r: _both(_get(_live_default(r), "bridges", "latency_ms_p99"), 25.0, lambda a, b: a <= b),
    ),
    (
        "the gcs's largest gap in its view of the fleet",
        "1.1 s",
        "≤ 0.25 s",
        lambda r: _fmt(_get(_live_default(r), "flight", "largest_view_gap_s"), "{:.2f} s"),
        lambda r: _both(_get(_live_default(r), "flight", "largest_view_gap_s"), 0.25, lambda a, b: a <= b),
    ),
    (
        f"`gcs simulate --duration-s 20`, separation on, {DEFAULT_AGENTS} agents",
        "11× real time",
        "≥ 40×",
        lambda r: _fmt(_get(_simulate(r, DEFAULT_AGENTS), "real_time_factor"), "{:.1f}×"),
        lambda r: _both(_get(_simulate(r, DEFAULT_AGENTS), "real_time_factor"), 40.0, lambda a, b: a >= b),
    ),
    (
        "sitl, vehicles per core at real time (489 flying, 10 Hz targets and positions)",
        "578",
        "≥ 1,500",
        lambda r: _fmt(_sitl_per_core(r), "{:,.0f}"),
        lambda r: _both(_sitl_per_core(r), 1500.0, lambda a, b: a >= b),
    ),
    (
        "CPU per simulated agent-second, 489 / 1,461 agents live",
        "0.023–0.028",
        "≤ 0.007",
        lambda r: " / ".join(_fmt(cpu_per_agent_second(_large(r, n)), "{:.4f}") for n in (489, 1461)),
        lambda r: _both(
            cpu_per_agent_second(_large(r, 489)),
            cpu_per_agent_second(_large(r, 1461)),
            lambda a, b: max(a, b) <= 0.007,
        ),
    ),
    (
        "489 / 1,461 agents live, the sitl's real-time factor",
        "0.098× / 0.037×",
        "≥ 0.5× / ≥ 0.15×",
        lambda r: " / ".join(
            _fmt(_get(_large(r, n), "sitl", "real_time_factor"), "{:.3f}×") for n in (489, 1461)
        ),
        lambda r: _both(
            _get(_large(r, 489), "sitl", "real_time_factor"),
            _get(_large(r, 1461), "sitl", "real_time_factor"),
            lambda a, b: a >= 0.5 and b >= 0.15,
        ),
    ),
    (
        "one bridge process (the default solver): RSS with its mission, ready",
        "162 MB for 4 bridges; imports scipy (0.6 s)",
        "≤ 60 MB, ready in ≤ 0.3 s",
        lambda r: (
            f"{_fmt(_get(_bridge_row(r), 'rss_mb'), '{:.0f} MB')}, {_fmt(_get(_bridge_row(r), 'ready_s'), '{:.2f} s')}"
            + (
                ""
                if _bridge_row(r) is None
                else f", scipy {'loaded' if _bridge_row(r)['loaded'] else 'not loaded'}"
            )
        ),
        lambda r: _both(
            _get(_bridge_row(r), "rss_mb"),
            _get(_bridge_row(r), "ready_s"),
            lambda mb, s: mb <= 60 and s <= 0.3,
        ),
    ),
    (
        f"`gcs simulate`, {HUGE_AGENTS:,} agents (8 layers on the 6-layer mission's 410 m square)",
        "0.0057× real time",
        "≥ 0.1×",
        lambda r: _fmt(_get(_simulate(r, HUGE_AGENTS), "real_time_factor"), "{:.4f}×"),
        lambda r: _both(_get(_simulate(r, HUGE_AGENTS), "real_time_factor"), 0.1, lambda a, b: a >= b),
    ),
    (
        "the gcs's CPU per vehicle over MAVProxy's, same 57 vehicles, same window",
        "(not measured)",
        "≤ 0.25×",
        lambda r: _fmt(_mavproxy_ratio(r), "{:.2f}×"),
        lambda r: _both(_mavproxy_ratio(r), 0.25, lambda a, b: a <= b),
    ),
]


def md_goals(results: dict) -> list[str]:
    """The table, one row per figure of issue 18 ("–": its part did not run)."""
    lines = ["| what | when filed | this run | goal | |", "|---|---|---|---|---|"]
    for what, filed, goal, figure, passed in ROWS:
        ok = passed(results)
        verdict = "–" if ok is None else ("PASS" if ok else "MISS")
        lines.append(f"| {what} | {filed} | {figure(results)} | {goal} | {verdict} |")
    return lines
