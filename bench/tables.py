"""The markdown of BENCHMARKS.md: one table per part of bench/run from its results, and the
sections of the earlier file that a partial run keeps."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _v(value, fmt: str = "{:.3g}") -> str:
    if value is None:
        return "–"
    return fmt.format(value) if isinstance(value, (int, float)) else str(value)


def md_method(doc: dict) -> list[str]:
    reports = doc.get("fleets") or doc.get("reports") or []
    if not reports:
        return ["(no method results)"]
    metrics: list[str] = []
    cells: dict[tuple[str, str], str] = {}
    labels = []
    for r in reports:
        label = f"{r['agents']:,} agents ({r['followers']:,} followers, {r['targets']:,} targets)"
        labels.append(label)
        for row in r["rows"]:
            if row["metric"] not in metrics:
                metrics.append(row["metric"])
            cells[(row["metric"], label)] = (
                f"{_v(row['value'])} {row['unit']}" if row["value"] is not None else "–"
            )
    lines = ["| metric | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for m in metrics:
        lines.append(f"| {m} | " + " | ".join(cells.get((m, lab), "–") for lab in labels) + " |")
    return lines


def md_law_vs_lloyd(doc: dict) -> list[str]:
    lines = [
        "| agents | the law, one follower (OSQP) | the law, one follower (closed form) | the law, batched | Lloyd step (whole fleet) | Lloyd per agent | positions each agent needs: law / Lloyd |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in doc.get("fleets") or doc.get("reports") or []:
        rows = {row["metric"]: row for row in r["rows"]}

        def val(prefix: str, rows: dict = rows) -> dict | None:
            return next((row for m, row in rows.items() if m.startswith(prefix)), None)

        osqp, closed = val("decide, single, osqp"), val("decide, single, closed")
        batched, lloyd = val("decide, batched"), val("Lloyd step")
        whole = None if lloyd is None or "median_s" not in lloyd["raw"] else lloyd["raw"]["median_s"] * 1e3
        need = (
            "–"
            if lloyd is None
            else f"{lloyd['raw'].get('law_positions_needed')} / {lloyd['raw'].get('positions_needed'):,}"
        )
        lines.append(
            f"| {r['agents']:,} | {_v(osqp and osqp['value'])} µs | {_v(closed and closed['value'])} µs | "
            f"{_v(batched and batched['value'])} µs/follower | {_v(whole)} ms | {_v(lloyd and lloyd['value'])} µs | {need} |"
        )
    return lines


def md_separation(doc: dict) -> list[str]:
    law = {r["targets"]: r for r in doc["law"]["rows"]}
    lines = [
        "| targets | latency | closest approach, with separation | 0.5 m of the plan at | law as written (0 ms): closest, 0.5 m at |",
        "|---|---|---|---|---|",
    ]
    for r in doc["cell"]["rows"]:
        w = law.get(r["targets"], {})
        lines.append(
            f"| {r['targets']} | {r['latency_ms']:.0f} ms | {r['min_separation_m']:.2f} m (agents {r['pair'][0]}, {r['pair'][1]}) | "
            f"{_v(r['converged_0p5_s'])} s | {_v(w.get('min_separation_m'))} m, {_v(w.get('converged_0p5_s'))} s |"
        )
    return lines


def md_maps(doc: dict) -> list[str]:
    s = doc["summary"]

    def sec(value: float | None) -> str:
        return "–" if value is None else f"{value:.1f} s"

    lines = [
        f"{s['maps']} seeded maps of six families (`covernet.mapgen`: Gaussian mixtures, rings, tight clusters, sparse "
        f"maps, targets on the zones' shared edges and vertices, uniform with a gradient) on the default mission "
        f"({doc['agents']} agents), {doc['duration_s']:.0f} s dry runs on ArduCopter-shaped vehicles; the plan that `gcs plan` "
        f"writes against Algorithm 1's own, the separation against the law alone on the same maps.",
        "",
        "| | with the separation (the plan that keeps the distance) | the law alone (Algorithm 1's plan) |",
        "|---|---|---|",
        f"| closest approach: minimum / 1st percentile | {s['closest_min_m']:.3f} m / {s['closest_p1_m']:.3f} m "
        f"({s['below_1m']} map(s) under 1.0 m) | {s['law_closest_min_m']:.3f} m / {s['law_closest_p1_m']:.3f} m |",
        f"| settled within 0.1 m of its plan within 20 s / 30 s / {doc['duration_s']:.0f} s | {s['settled_20_s']:.0%} / "
        f"{s['settled_30_s']:.0%} / {s['settled_60_s']:.0%} | {s['law_settled_20_s']:.0%} / {s['law_settled_30_s']:.0%} / "
        f"{s['law_settled_60_s']:.0%} |",
        f"| time to 0.1 m: median / worst (never: the flight's length) | {sec(s['median_s'])} / {sec(s['worst_s'])} | "
        f"{sec(s['law_median_s'])} / {sec(s['law_worst_s'])} |",
        "",
        f"Ratio of the medians: {s['median_s'] / s['law_median_s']:.2f}. Algorithm 1's own plan keeps "
        f"{doc['clear_m']:g} m on {s['feasible_maps']} of {s['maps']} maps; on {s['feasible_unchanged']} of them the plan is "
        f"Algorithm 1's exactly (locational cost ratio {_v(s['cost_ratio_feasible_max'], '{:.4f}')} at most); over all maps "
        f"the cost is {_v(s['cost_ratio_median'], '{:.3f}')}x Algorithm 1's (median; where it is not nil), "
        f"{_v(s['cost_ratio_max'], '{:.3f}')}x at worst, at most {s['cost_extra_max']:.3f} m² more. "
        f"{s['blocked_maps']} map(s) had a zone too small for the distance (`gcs plan` says so); median followers "
        f"pushed per map {s['pushed_median']:.0f}.",
        "",
        "| family | maps | closest minimum | settled within 30 s | median to 0.1 m | the law alone | Algorithm 1 feasible | cost / Algorithm 1's (median) | blocked |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for fam, f in doc["families"].items():
        lines.append(
            f"| {fam} | {f['maps']} | {f['closest_min_m']:.3f} m | {f['settled_30_s']:.0%} | {sec(f['median_s'])} | "
            f"{sec(f['law_median_s'])} | {f['feasible_maps']} | {_v(f['cost_ratio_median'], '{:.3f}')} | {f['blocked_maps']} |"
        )
    return lines


def md_sitl(doc: dict) -> list[str]:
    sizes = doc.get("sizes", [])
    # runs from before the limit was measured have no limit columns
    limit = any("limit_vehicles_per_core" in s for s in sizes)
    head = "| vehicles | flat out (× real time) | vehicles per core at real time |"
    if limit:
        head += " limit (vehicles per core, same run) | sitl / limit |"
    head += " CPU per vehicle | LOCAL_POSITION_NED rate | missed |"
    if limit:
        head += " targets | flying | client CPU |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for s in sizes:
        row = f"| {s['vehicles']:,} | {_v(s['real_time_factor_flat_out'])} | {_v(s['vehicles_per_core_real_time'], '{:.0f}')} |"
        if limit:
            row += f" {_v(s.get('limit_vehicles_per_core'), '{:.0f}')} | {_v(s.get('ratio_to_limit'))} × |"
        row += (
            f" {_v(s['cpu_per_vehicle_pct'])} % | {_v(s['lpn_rate_hz'])} Hz | {_v(s['lpn_missed_pct'])} % |"
        )
        if limit:
            row += (
                f" {_v(s.get('targets_hz'))} Hz | {_v(s.get('flying'))} | {_v(s.get('client_cpu_pct'))} % |"
            )
        lines.append(row)
    if limit:
        lines += [
            "",
            "sitl / limit: the sitl's CPU per simulated vehicle-second over the limit's (a bare "
            "pymavlink-and-UDP loop with the sitl's vectorized physics, measured in the same run).",
        ]
    lat = doc.get("latency") or {}
    if lat:
        lines += [
            "",
            "Command round trip and world query: " + ", ".join(f"{k} {_v(v)}" for k, v in lat.items()),
        ]
    return lines


def md_live(doc: dict) -> list[str]:
    lines = [
        "| agents | bridge processes | setpoints per vehicle (median) | ticks missed | latency p50 / p99 | all processes while covering | to 0.5 m of the plan | closest approach (sitl truth) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(doc.values(), key=lambda r: r.get("agents", 0)):
        b, res, f = r["bridges"], r["resources"], r["flight"]
        procs = res.get("by_kind", {}).get("agent-bridge", {}).get("processes")
        lines.append(
            f"| {r['agents']} | {_v(procs)} | {_v(b.get('setpoint_rate_hz_median'))} Hz | {_v(b.get('missed_pct'))} % | "
            f"{_v(b.get('latency_ms_p50'))} / {_v(b.get('latency_ms_p99'))} ms | {_v(res.get('coverage_cores'))} cores | "
            f"{_v(f.get('converged_0p5_s'))} s | {_v(f.get('min_separation_m'))} m |"
        )
    return lines


def md_simulate(doc: list) -> list[str]:
    lines = [
        "| agents | simulated s | real-time factor | flight computed in | whole command |",
        "|---|---|---|---|---|",
    ]
    for r in doc:
        lines.append(
            f"| {r['agents']:,} | {r['duration_s']:g} | {_v(r['real_time_factor'])}× | "
            f"{_v(r['flight_wall_s'])} s | {_v(r['command_wall_s'])} s |"
        )
    return lines


def md_mavproxy(doc: dict) -> list[str]:
    from bench.bench_mavproxy import report

    return report(doc)


def md_liveview(doc: dict) -> list[str]:
    from bench.bench_liveview import report

    return report(doc)


def md_bridge(doc: dict) -> list[str]:
    from bench.bench_bridge import report

    return report(doc)


def md_recorder(doc: dict) -> list[str]:
    lines = [
        "| agents | messages/s at the live rate | recorder CPU at the live rate | file size | sustained write | `gcs log summary` |",
        "|---|---|---|---|---|---|",
    ]
    for r in sorted(doc.values(), key=lambda r: r["agents"]):
        live, sus, summ = r["live"], r["sustained"], r["summary"]
        agents = r["agents"]
        lines.append(
            f"| {agents} | {live['messages_per_s']:,.0f} | {live['cpu_fraction_of_core'] * 100:.1f} % of a core | "
            f"{live['bytes_per_agent_minute'] / 1e3:.0f} kB per agent-minute ({live['mb_per_hour']:.0f} MB/h) | "
            f"{sus['messages_per_s']:,.0f} messages/s | {summ['s_per_gb']:.0f} s per GB |"
        )
    return lines


def md_large(doc: dict) -> list[str]:
    lines = [
        "| agents | speed factor asked / sitl ran at | outcome | to 0.5 m / 0.1 m of the plan (simulated s from coverage start) | worst final error | closest approach (sitl truth) | setpoints per vehicle (median, wall Hz) | ticks missed | state → setpoint p50 / p99 (wall) | processes, cores while covering | wall time |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(doc.values(), key=lambda r: r["layers"]):
        if "agents" not in r:
            lines.append(
                f"| {r['layers']} layers | {r['speedup']} | exit {r['exit_code']}, no summary | | | | | | | | {r['wall_s']:.0f} s |"
            )
            continue
        b, f, s = r["bridges"], r["flight"], r.get("sitl") or {}
        res = r["resources"]
        procs = sum(e.get("processes", 0) for e in res.get("by_kind", {}).values())
        sep = f.get("min_separation") or {}
        closest = (
            f"{_v(f.get('min_separation_m'))} m (agents {sep['agents'][0]} and {sep['agents'][1]}, {sep['t_s']:.1f} s)"
            if f.get("min_separation_m") is not None and sep.get("agents")
            else "–"
        )
        lines.append(
            f"| {r['agents']:,} | {r['speedup']} / {_v(s.get('real_time_factor'))} | {r['outcome']} | "
            f"{_v(f.get('converged_0p5_s'))} / {_v(f.get('converged_0p1_s'))} s | {_v(f.get('final_max_error_m'))} m | {closest} | "
            f"{_v(b.get('setpoint_rate_hz_median'))} | {_v(b.get('missed_pct'))} % | "
            f"{_v(b.get('latency_ms_p50'))} ms / {_v(b.get('latency_ms_p99'))} ms | {procs}, {_v(res.get('coverage_cores'))} | {r['wall_s']:.0f} s |"
        )
    lines += [
        "",
        "The bridges' separation counters in the same runs: corrections made / proximity readings too old to use "
        "(the vehicle braked instead) / holds for a stale neighbour: "
        + "; ".join(
            f"{r['agents']:,} agents {r['bridges'].get('separation_acts', 0):,} / {r['bridges'].get('nearby_stale', 0):,} / {r['bridges'].get('stale_holds', 0):,}"
            for r in sorted(doc.values(), key=lambda r: r["layers"])
            if "agents" in r
        )
        + ".",
        "",
        "Zone queries to the sitl's target sensor / follower decisions (a query goes out when the zone leaves "
        "the region the last answer covered): "
        + "; ".join(
            f"{r['agents']:,} agents {r['bridges'].get('sensor_queries', 0):,} / {r['bridges'].get('decisions', 0):,}"
            f" ({_share(r['bridges'].get('sensor_queries', 0), r['bridges'].get('decisions'))}), "
            f"{(r.get('sitl') or {}).get('sensor_answers', 0):,} answered"
            for r in sorted(doc.values(), key=lambda r: r["layers"])
            if "agents" in r
        )
        + ".",
    ]
    recorded = [r for r in sorted(doc.values(), key=lambda r: r["layers"]) if r.get("recorder")]
    if recorded:
        lines += [
            "",
            "The gcs recorded each flight (`gcs up --record`): "
            + "; ".join(_md_recorded(r) for r in recorded)
            + ". `gcs log summary` of the log finds the convergence time and closest approach as the gcs saw them.",
        ]
    return lines


def _share(part: float, whole: float | None) -> str:
    return f"{100.0 * part / whole:.0f} %" if whole else "–"


def _md_recorded(r: dict) -> str:
    rec, rev = r["recorder"], r.get("review") or {}
    text = (
        f"{r['agents']:,} agents {rec['messages']:,} messages, {rec['bytes'] / 1e6:.0f} MB, "
        f"{rec['dropped']:,} not recorded"
    )
    if rev.get("error"):
        text += f"; `gcs log summary` failed ({rev['error']})"
    elif rev:
        text += (
            f"; its review took {rev['wall_s']:.0f} s and found 0.5 m at {_v(rev.get('converged_0p5_s'))} s, "
            f"closest {_v(rev.get('min_separation_m'))} m"
        )
    return text


#: The live view's section title (issue 19).
LIVEVIEW_TITLE = (
    "The live view: a Foxglove viewer's cost to the gcs, and a stuck one (`bench.bench_liveview`)"
)


def earlier_sections(path: Path) -> tuple[str, dict[str, str]]:
    """The sections of an earlier report, by title (the text under each ``## `` heading), and the
    line that says when it was written ("" if there is none)."""
    if not path.exists():
        return "", {}
    text = path.read_text()
    written = next((line for line in text.splitlines() if line.startswith("Written by")), "")
    sections: dict[str, str] = {}
    for chunk in text.split("\n## ")[1:]:
        title, _, body = chunk.partition("\n")
        sections[title.strip()] = body.strip("\n")
    return written, sections


def render(
    results: dict, info: dict, command: str, durations: dict, earlier: tuple[str, dict[str, str]] = ("", {})
) -> str:
    out = [
        "# Benchmarks",
        "",
        f"Written by `{command}` on {info['date']} — {info['cpu']}, {info['cores']} cores, {info['memory_gb']} GiB, "
        f"Python {info['python']} ({info['platform']}); load average at the start {info['load']}.",
        "Every figure below is reproduced by running the same command; on this shared 2-core machine the live",
        "figures move by ±40 % with the machine's load (see the README).",
        "",
    ]
    sections = [
        ("method", "The method: planning, decisions, dry run (`bench.bench_method`)", md_method),
        ("method", "The decentralized law against a Lloyd step (same run)", md_law_vs_lloyd),
        (
            "separation",
            "Separation through the sitl's vehicle model, by latency (`bench.bench_separation`, 57 agents, 30 s)",
            md_separation,
        ),
        (
            "maps",
            "Random maps: the plan and the separation on maps nobody planned for (`bench.bench_maps`)",
            md_maps,
        ),
        ("simulate", "`gcs simulate` as users run it (separation on)", md_simulate),
        ("sitl", "sitl: vehicles per core (`bench.bench_sitl`)", md_sitl),
        ("live", "The live fleet, real time (`bench.bench_live --layers ...`)", md_live),
        ("mavproxy", "The gcs against MAVProxy on the same vehicles (`bench.bench_mavproxy`)", md_mavproxy),
        ("liveview", LIVEVIEW_TITLE, md_liveview),
        ("bridge", "A bridge process: start-up and memory (`bench.bench_bridge`)", md_bridge),
        ("recorder", "The flight recorder (`bench.bench_recorder --layers ...`)", md_recorder),
        ("large", "Large live fleets, slower than real time (`gcs up --speedup`)", md_large),
    ]
    from bench.goals import md_goals

    out += [
        "## Issue 18: every figure against its goal",
        "",
        '(from the parts of this run; "–": its part did not run. The sections below give each in full.)',
        "",
        *md_goals(results),
        "",
    ]
    written, before = earlier
    for key, title, fn in sections:
        out += [f"## {title}", ""]
        if key not in results:
            kept = before.get(title, "")
            if kept and not kept.startswith("(not run this time"):
                # a part left out keeps the figures of the report it replaces, saying whose
                if not kept.startswith("(not run this time; "):
                    when = written.removeprefix("Written by ").split(" — ")[0] or "an earlier run"
                    kept = f"(not run this time; the figures of {when}.)\n\n{kept}"
                out += [kept, ""]
            else:
                out += ["(not run this time)", ""]
            continue
        out += [*fn(results[key]), "", f"({durations.get(key, 0):.0f} s)", ""]
    notes = REPO / "bench" / "NOTES.md"
    if notes.exists():
        out += [notes.read_text().rstrip(), ""]
    return "\n".join(out)
