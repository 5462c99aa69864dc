"""Every benchmark of the project, one after the other on a quiet machine, and BENCHMARKS.md
from their JSON: planning, decisions and the dry run, the decentralized law against a Lloyd
step, sitl vehicles per core, the live fleet's rate, latency and CPU, the flight recorder —
each over at least three fleet sizes — and the large live fleets.

Run: ``bench/run [--quick] [--large] [--out BENCHMARKS.md] [--skip live,...]`` (about 40
minutes, 20 of them the 200 random maps; quick about 10; ``--large`` adds the 489- and
1,461-agent live fleets, an hour). Each benchmark's own output goes to stderr as it runs.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.bench_method import machine_info

REPO = Path(__file__).resolve().parent.parent
PARTS = ("method", "separation", "maps", "sitl", "live", "recorder", "large")
#: Random maps of the default mission (bench.bench_maps): how many, and each dry run's length.
MAPS = 200
MAPS_QUICK = 30
MAPS_DURATION_S = 60
#: Follower layers of the live scaling table at real time (9, 21, 57 agents; at 165 the sitl
#: falls to a few per cent of real time on 2 cores, see the large fleets).
LIVE_LAYERS = (1, 2, 3)
#: The large live fleets, slower than real time: (layers, speed factor, fleet file in deploy/);
#: 489 and 1,461 agents over 400 m and 600 m squares (the default 100 m square is too small).
LARGE = ((5, 0.1, "large-5-layers.toml"), (6, 0.05, "large-6-layers.toml"))
#: Simulated seconds of coverage before a large run gives up converging, and wall seconds
#: before bench/run stops one.
LARGE_MAX_COVERAGE_S = 90
LARGE_TIMEOUT_S = 5400


def say(text: str) -> None:
    print(f"[bench/run {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def run(args: list[str], timeout_s: float) -> float:
    say(" ".join(args))
    started = time.monotonic()
    proc = subprocess.run([sys.executable, *args], cwd=REPO, stdout=sys.stderr, timeout=timeout_s)
    if proc.returncode != 0:
        raise SystemExit(f"bench/run: {' '.join(args)} failed with exit code {proc.returncode}")
    return time.monotonic() - started


def machine() -> dict:
    """bench_method's machine description, with the memory and the load at the start."""
    info = machine_info()
    info["memory_gb"] = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    info["load"] = [round(x, 2) for x in os.getloadavg()]
    info["date"] = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return info


# ----------------------------------------------------------------------------- the parts


def part_method(tmp: Path, quick: bool) -> dict:
    out = tmp / "method.json"
    run(["-m", "bench.bench_method", "--json", str(out), *(["--quick"] if quick else [])], 3600)
    return json.loads(out.read_text())


def part_separation(tmp: Path, quick: bool) -> dict:
    out: dict = {}
    for key, extra, latencies in (("law", ["--no-separation"], "0"), ("cell", [], "0,100,200")):
        path = tmp / f"separation-{key}.json"
        run(
            [
                "-m",
                "bench.bench_separation",
                "--latency-ms",
                latencies,
                "--duration-s",
                "30",
                "--json",
                str(path),
                *extra,
            ],
            1800,
        )
        out[key] = json.loads(path.read_text())
    return out


def part_maps(tmp: Path, quick: bool) -> dict:
    out = tmp / "maps.json"
    count = MAPS_QUICK if quick else MAPS
    run(
        [
            "-m",
            "bench.bench_maps",
            "--maps",
            str(count),
            "--duration-s",
            str(MAPS_DURATION_S),
            "--json",
            str(out),
        ],
        7200,
    )
    doc = json.loads(out.read_text())
    doc.pop("rows", None)
    return doc


def part_sitl(tmp: Path, quick: bool) -> dict:
    out = tmp / "sitl.json"
    run(["-m", "bench.bench_sitl", "--json", str(out), *(["--quick"] if quick else [])], 3600)
    return json.loads(out.read_text())


def part_live(tmp: Path, quick: bool) -> dict:
    out = tmp / "live.json"
    layers = LIVE_LAYERS
    coverage_s = "15" if quick else "25"
    run(
        [
            "-m",
            "bench.bench_live",
            "--layers",
            ",".join(map(str, layers)),
            "--coverage-s",
            coverage_s,
            "--json",
            str(out),
        ],
        3600,
    )
    return json.loads(out.read_text())


def part_recorder(tmp: Path, quick: bool) -> dict:
    out: dict = {}
    for layers in (2, 3, 4):
        path = tmp / f"recorder-{layers}.json"
        run(["-m", "bench.bench_recorder", "--quick", "--layers", str(layers), "--json", str(path)], 1800)
        out[str(layers)] = json.loads(path.read_text())
    return out


def part_large(tmp: Path, quick: bool) -> dict:
    out: dict = {}
    for layers, speed, name in LARGE[:1] if quick else LARGE:
        fleet = REPO / "deploy" / name
        doc_path, log_path = tmp / f"large-{layers}.json", tmp / f"large-{layers}.mcap"
        cmd = ["-m", "gcs", "up", "--fleet", str(fleet), "--speedup", str(speed), "--until", "converged"]
        cmd += [
            "--max-coverage-s",
            str(LARGE_MAX_COVERAGE_S),
            "--json",
            str(doc_path),
            "--record",
            str(log_path),
        ]
        say(" ".join(cmd))
        started = time.monotonic()
        proc = subprocess.run(
            [sys.executable, *cmd], cwd=REPO, stdout=sys.stderr, stderr=sys.stderr, timeout=LARGE_TIMEOUT_S
        )
        entry = {
            "layers": layers,
            "speedup": speed,
            "exit_code": proc.returncode,
            "wall_s": time.monotonic() - started,
        }
        if doc_path.exists():
            doc = json.loads(doc_path.read_text())
            entry.update(
                agents=len(doc["agents"]),
                outcome=doc.get("outcome"),
                flight=doc.get("flight", {}),
                bridges=doc["processes"]["bridges"],
                sitl=doc["processes"].get("sitl"),
                resources=doc["resources"],
                recorder=doc.get("recorder"),
            )
        if log_path.exists():
            entry["review"] = _review(tmp, log_path)
            log_path.unlink()
        out[str(layers)] = entry
    return out


def _review(tmp: Path, log_path: Path) -> dict:
    """``gcs log summary`` of a large flight's log: how long it takes, and what it finds."""
    summary_path = tmp / "review.json"
    args = ["-m", "gcs", "log", "summary", "-q", "--out", str(summary_path), str(log_path)]
    say(" ".join(args))
    started = time.monotonic()
    proc = subprocess.run([sys.executable, *args], cwd=REPO, stdout=subprocess.DEVNULL, timeout=1800)
    wall_s = time.monotonic() - started
    if proc.returncode != 0 or not summary_path.exists():
        return {"wall_s": wall_s, "bytes": log_path.stat().st_size, "error": f"exit {proc.returncode}"}
    flight = json.loads(summary_path.read_text()).get("flight") or {}
    return {
        "wall_s": wall_s,
        "bytes": log_path.stat().st_size,
        "converged_0p5_s": flight.get("converged_0p5_s"),
        "min_separation_m": flight.get("min_separation_m"),
    }


# ------------------------------------------------------------------------------- the report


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
    lines = [
        "| vehicles | flat out (× real time) | vehicles per core at real time | CPU per vehicle | LOCAL_POSITION_NED rate | missed |",
        "|---|---|---|---|---|---|",
    ]
    for s in doc.get("sizes", []):
        lines.append(
            f"| {s['vehicles']:,} | {_v(s['real_time_factor_flat_out'])} | {_v(s['vehicles_per_core_real_time'], '{:.0f}')} | "
            f"{_v(s['cpu_per_vehicle_pct'])} % | {_v(s['lpn_rate_hz'])} Hz | {_v(s['lpn_missed_pct'])} % |"
        )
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
        ("sitl", "sitl: vehicles per core (`bench.bench_sitl`)", md_sitl),
        ("live", "The live fleet, real time (`bench.bench_live --layers ...`)", md_live),
        ("recorder", "The flight recorder (`bench.bench_recorder --layers ...`)", md_recorder),
        ("large", "Large live fleets, slower than real time (`gcs up --speedup`)", md_large),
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer sizes and samples (about 5 minutes)")
    ap.add_argument(
        "--out", type=Path, default=REPO / "BENCHMARKS.md", help="the report (default BENCHMARKS.md)"
    )
    ap.add_argument("--skip", default="", help=f"parts to leave out, comma-separated ({', '.join(PARTS)})")
    ap.add_argument(
        "--large",
        action="store_true",
        help="also fly the 5- and 6-layer fleets live, slower than real time (an hour; see BENCHMARKS.md)",
    )
    ap.add_argument("--json", type=Path, default=None, help="also keep every result as JSON")
    args = ap.parse_args(argv)
    skip = {s for s in args.skip.split(",") if s} | (set() if args.large else {"large"})
    if skip - set(PARTS):
        ap.error(f"--skip takes {', '.join(PARTS)}")
    info = machine()
    results: dict = {}
    durations: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench-run-") as tmp:
        for part in PARTS:
            if part in skip:
                continue
            started = time.monotonic()
            results[part] = globals()[f"part_{part}"](Path(tmp), args.quick)
            durations[part] = time.monotonic() - started
            if args.json:  # what is done survives a run stopped later
                args.json.write_text(
                    json.dumps({"machine": info, "results": results, "durations_s": durations}, indent=1)
                )
    command = (
        "bench/run"
        + (" --quick" if args.quick else "")
        + (" --large" if args.large else "")
        + (f" --skip {args.skip}" if args.skip else "")
    )
    args.out.write_text(render(results, info, command, durations, earlier_sections(args.out)))
    if args.json:
        args.json.write_text(
            json.dumps({"machine": info, "results": results, "durations_s": durations}, indent=1)
        )
    say(f"wrote {args.out} ({sum(durations.values()):.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
