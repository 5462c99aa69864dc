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

from bench import fleets as fleets_mod
from bench.benchutil import machine_info
from bench.tables import earlier_sections, render

REPO = Path(__file__).resolve().parent.parent
PARTS = (
    "method",
    "simulate",
    "separation",
    "maps",
    "sitl",
    "live",
    "mavproxy",
    "liveview",
    "bridge",
    "recorder",
    "large",
)
#: Random maps of the default mission (bench.bench_maps): how many, and each dry run's length.
MAPS = 200
MAPS_QUICK = 30
MAPS_DURATION_S = 60
#: Follower layers of the live scaling table at real time (9, 21, 57 agents; at 165 the sitl
#: falls to a few per cent of real time on 2 cores, see the large fleets).
LIVE_LAYERS = (1, 2, 3)
#: The large live fleets, slower than real time: (layers, speed factor asked, fleet file in
#: deploy/); 489 and 1,461 agents over 400 m and 600 m squares (the default 100 m square is too
#: small). The factors asked are issue 18's goals, so the sitl's real-time factor measured is
#: what the machine can do up to the goal (asked 0.1, it could never show 0.5).
LARGE = ((5, 0.5, "large-5-layers.toml"), (6, 0.15, "large-6-layers.toml"))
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


def part_simulate(tmp: Path, quick: bool) -> list[dict]:
    """``gcs simulate`` as users run it (separation on, ArduCopter-shaped vehicles): the default
    mission for 20 s, and (not quick) the 8-layer fleet of 13,125 agents for 1 s, on the 6-layer
    mission's 410 m square of uniform targets (in the default 100 m square its plan cannot keep
    the distance, and placing it took over 8 minutes before the dry run began)."""
    out = []
    runs = (("fleet.toml", 3, 20.0, None),) + (() if quick else (("large-6-layers.toml", 8, 1.0, 4),))
    for base, layers, duration_s, port_stride in runs:
        fleet = fleets_mod.fleet_with_layers(
            REPO / "deploy" / base, layers, tmp / f"sim-{layers}.toml", port_stride
        )
        doc_path = tmp / f"simulate-{layers}.json"
        started = time.monotonic()
        cmd = ["-m", "gcs", "simulate", "-q", "--fleet", str(fleet), "--duration-s", str(duration_s)]
        run([*cmd, "--json", str(doc_path)], 7200)
        doc = json.loads(doc_path.read_text())
        flight = doc["flight"]
        out.append(
            {
                "layers": layers,
                "agents": len(doc["agents"]),
                "duration_s": duration_s,
                "real_time_factor": flight["real_time_factor"],
                "flight_wall_s": flight.get("wall_s"),
                "command_wall_s": round(time.monotonic() - started, 2),
            }
        )
    return out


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


def part_mavproxy(tmp: Path, quick: bool) -> dict:
    out = tmp / "mavproxy.json"
    # the first run makes MAVProxy's own venv from PyPI (about 30 s)
    run(["-m", "bench.bench_mavproxy", "--window-s", "15" if quick else "30", "--json", str(out)], 1200)
    return json.loads(out.read_text())


def part_liveview(tmp: Path, quick: bool) -> dict:
    out = tmp / "liveview.json"
    run(["-m", "bench.bench_liveview", "--window-s", "10" if quick else "20", "--json", str(out)], 1800)
    return json.loads(out.read_text())


def part_bridge(tmp: Path, quick: bool) -> dict:
    out = tmp / "bridge.json"
    run(["-m", "bench.bench_bridge", "--repeat", "1" if quick else "3", "--json", str(out)], 600)
    return json.loads(out.read_text())


def part_recorder(tmp: Path, quick: bool) -> dict:
    out: dict = {}
    for layers in (2, 3, 4):
        path = tmp / f"recorder-{layers}.json"
        run(["-m", "bench.bench_recorder", "--quick", "--layers", str(layers), "--json", str(path)], 1800)
        out[str(layers)] = json.loads(path.read_text())
    return out


def part_large(tmp: Path, quick: bool, layers_wanted: set[int] | None = None) -> dict:
    out: dict = {}
    for layers, speed, name in LARGE[:1] if quick else LARGE:
        if layers_wanted is not None and layers not in layers_wanted:
            continue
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
    ap.add_argument(
        "--large-layers",
        default=None,
        help="with --large, only these follower layers, comma-separated (5: 489 agents, 6: 1,461)",
    )
    ap.add_argument("--json", type=Path, default=None, help="also keep every result as JSON")
    args = ap.parse_args(argv)
    large_layers = None
    if args.large_layers:
        try:
            large_layers = {int(x) for x in args.large_layers.split(",") if x}
        except ValueError:
            ap.error("--large-layers takes follower layers, comma-separated (5, 6)")
        if large_layers - {layers for layers, _, _ in LARGE}:
            ap.error(f"--large-layers takes {', '.join(str(layers) for layers, _, _ in LARGE)}")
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
            if part == "large":
                results[part] = part_large(Path(tmp), args.quick, large_layers)
            else:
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
        + (f" --large-layers {args.large_layers}" if args.large_layers else "")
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
