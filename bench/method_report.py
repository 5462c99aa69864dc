"""What bench_method measures, as rows of a report per fleet, and how the report is printed
(markdown) and kept (JSON)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from bench.benchutil import format_value


@dataclass
class Row:
    """One measurement, as printed and as written to JSON.

    Attributes:
        metric: what was measured.
        value: the figure (None when it could not be measured).
        unit: of ``value``.
        detail: how it was measured, or why it was not.
        goal: the goal as text ("" for none).
        verdict: "PASS", "MISS" or "" (no goal).
        raw: extra numbers for the JSON report.
    """

    metric: str
    value: float | None
    unit: str
    detail: str = ""
    goal: str = ""
    verdict: str = ""
    raw: dict = field(default_factory=dict)


@dataclass
class FleetReport:
    """Everything measured on one fleet."""

    label: str
    layers: int
    agents: int
    followers: int
    targets: int
    rows: list[Row] = field(default_factory=list)


def render(machine: dict, memory: str, reports: list[FleetReport]) -> str:
    """The whole report as aligned text."""
    averages = machine["load_average"] or []
    load = ", ".join(f"{x:.2f}" for x in averages) or "unknown"
    busy = ": other processes were using the CPU" if averages and averages[0] >= 0.5 else ""
    lines = [
        "covernet method benchmark",
        f"  date      {machine['date']}",
        f"  machine   {machine['platform']}",
        f"  cpu       {machine['cpu']}, {machine['cores']} cores ({machine['usable_cores']} usable)",
        f"  python    {machine['python']}   numpy {machine['numpy']}   scipy {machine['scipy']}"
        f"   osqp {machine['osqp']}",
        f"  memory    capped at {memory}",
        f"  load      {load} (1, 5, 15 min averages at the start){busy}",
        "",
        "fleets: square (-50,-50)..(50,50), core (0,0), leaders at 10 m; ellipse targets",
    ]
    for r in reports:
        lines.append(
            f"  {r.label:>14}  {r.layers} layers, {r.followers:>6,} followers, {r.targets:>9,} targets"
        )
    header = ("fleet", "measurement", "value", "unit", "goal", "result", "how")
    table = [header]
    for r in reports:
        for k, row in enumerate(r.rows):
            name = r.label if k == 0 else ""
            table.append(
                (name, row.metric, format_value(row.value), row.unit, row.goal, row.verdict, row.detail)
            )
        table.append(None)
    widths = [max(len(t[c]) for t in table if t is not None) for c in range(len(header) - 1)]
    right = {2}
    lines.append("")
    for t in table:
        if t is None:
            lines.append("")
            continue
        cells = [t[c].rjust(w) if c in right else t[c].ljust(w) for c, w in enumerate(widths)]
        lines.append("  ".join([*cells, t[-1]]).rstrip())
        if t is header:
            lines.append("  ".join("-" * w for w in widths) + "  " + "-" * 3)
    goals = [row for r in reports for row in r.rows if row.verdict]
    passed = sum(row.verdict == "PASS" for row in goals)
    lines.append(f"goals: {passed} of {len(goals)} met")
    return "\n".join(lines)


def to_json(machine: dict, memory: str, reports: list[FleetReport]) -> dict:
    """The report as JSON-ready data."""
    return {"machine": machine, "memory_cap": memory, "fleets": [asdict(r) for r in reports]}
