"""Benchmark of the live fleet: ``gcs up`` with every process real (router, sitl, bridges, gcs)
on loopback, flying the built-in default mission (57 agents) for a fixed time of coverage.

It prints, from what the sitl and the bridges report on exit and from ``/proc``:

* setpoints per vehicle per second and the share of control ticks missed;
* neighbour state -> setpoint latency, p50 and p99, counted from the neighbour's publication
  (its wall clock when it published) and from the arrival of the newest state used;
* CPU (cores while covering, CPU seconds) and peak RSS, per process kind, per process and in all;
* convergence against Algorithm 1's plan, at real time;

and the goals of issue 4 next to them (>= 20 Hz, < 1 % missed, p50 <= 5 ms, p99 <= 25 ms, all
processes under 1.5 cores).

Run: ``python -m bench.bench_live [--fleet F] [--coverage-s S] [--bridges-per-process K|auto]
[--json PATH]``. It takes about a minute per run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import fleets as fleets_mod

REPO = Path(__file__).resolve().parent.parent


def progress(text: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def run_up(fleet: Path, coverage_s: float, per_process: str, out: Path) -> dict:
    """One ``gcs up`` run; its summary document."""
    cmd = [
        sys.executable,
        "-m",
        "gcs",
        "up",
        "--fleet",
        str(fleet),
        "--until",
        str(coverage_s),
        "--bridges-per-process",
        per_process,
        "--json",
        str(out),
    ]
    progress("running " + " ".join(cmd[1:]))
    started = time.time()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr[-4000:])
        raise SystemExit(f"bench_live: gcs up failed with exit code {proc.returncode}")
    progress(f"gcs up done in {time.time() - started:.0f} s")
    return json.loads(out.read_text())


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def report(doc: dict, per_process: str) -> list[str]:
    b = doc["processes"]["bridges"]
    sitl = doc["processes"].get("sitl", {})
    r = doc["resources"]
    f = doc["flight"]
    n = len(doc["agents"])
    kinds = r["by_kind"]
    bridges = kinds["agent-bridge"]["processes"]
    lines = [
        f"live fleet: {doc['fleet']} ({n} agents), {bridges} agent-bridge processes "
        f"(--bridges-per-process {per_process}), router, sitl, gcs; {doc['outcome']}",
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
        f"{time.strftime('%Y-%m-%d')}",
        "",
        f"{'figure':<46} {'value':>12}   goal",
        f"{'setpoints per vehicle, median (Hz)':<46} {b['setpoint_rate_hz_median']:>12.2f}   >= 20   "
        f"{verdict(b['setpoint_rate_hz_median'] >= 19.9)}",
        f"{'setpoints per vehicle, slowest (Hz)':<46} {b['setpoint_rate_hz_min']:>12.2f}",
        f"{'control ticks missed (%)':<46} {b['missed_pct']:>12.2f}   < 1    {verdict(b['missed_pct'] < 1.0)}",
        f"{'latency from publication, p50 (ms)':<46} {b['latency_ms_p50']:>12.2f}   <= 5   "
        f"{verdict(b['latency_ms_p50'] <= 5.0)}",
        f"{'latency from publication, p99 (ms)':<46} {b['latency_ms_p99']:>12.2f}   <= 25  "
        f"{verdict(b['latency_ms_p99'] <= 25.0)}",
        f"{'latency from arrival, p50 (ms)':<46} {b['reaction_ms_p50']:>12.2f}",
        f"{'latency from arrival, p99 (ms)':<46} {b['reaction_ms_p99']:>12.2f}",
        f"{'all processes while covering (cores)':<46} {r['coverage_cores']:>12.3f}   < 1.5  "
        f"{verdict(r['coverage_cores'] < 1.5)}",
        f"{'all processes over the run (cores)':<46} {r['mean_cores']:>12.3f}",
        f"{'sitl real-time factor':<46} {sitl.get('real_time_factor', float('nan')):>12.3f}",
        f"{'converged to 0.5 m after coverage start (s)':<46} {_f(f.get('converged_0p5_s')):>12}   <= 15  "
        f"{verdict(f.get('converged_0p5_s') is not None and f['converged_0p5_s'] <= 15.0)}",
        f"{'converged to 0.1 m after coverage start (s)':<46} {_f(f.get('converged_0p1_s')):>12}",
        f"{'minimum separation (m)':<46} {_f(f.get('min_separation_m')):>12}",
        "",
        f"{'process kind':<14} {'procs':>5} {'CPU s':>8} {'CPU s/proc':>10} {'RSS MB/proc':>11} {'RSS MB all':>10}",
    ]
    for kind, e in kinds.items():
        lines.append(
            f"{kind:<14} {e['processes']:>5} {e['cpu_s']:>8.1f} {e['cpu_s'] / e['processes']:>10.2f} "
            f"{e['peak_rss_mb_max']:>11.0f} {e['peak_rss_mb_total']:>10.0f}"
        )
    lines.append(
        f"{'all':<14} {sum(e['processes'] for e in kinds.values()):>5} {r['total_cpu_s']:>8.1f} "
        f"{'':>10} {'':>11} {sum(e['peak_rss_mb_total'] for e in kinds.values()):>10.0f}"
    )
    lines.append(f"(CPU seconds over the whole run of {r['wall_s']} s, bring-up included)")
    return lines


def _f(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--fleet", type=Path, default=REPO / "deploy" / "fleet.toml", help="fleet file (default mission)"
    )
    parser.add_argument(
        "--layers",
        default=None,
        help="fly the fleet file with these follower layers instead, comma-separated (1,2,3: 9, 21, 57 agents)",
    )
    parser.add_argument("--coverage-s", type=float, default=30.0, help="seconds of coverage to fly")
    parser.add_argument(
        "--bridges-per-process",
        default="auto",
        help="agents per agent-bridge process (1, 4, ... or auto); several values: comma-separated",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    args = parser.parse_args(argv)
    results = {}
    with tempfile.TemporaryDirectory(prefix="bench-live-") as tmp:
        fleets = [("", args.fleet)]
        if args.layers:
            fleets = [
                (
                    f"layers={n}:",
                    fleets_mod.fleet_with_layers(args.fleet, int(n), Path(tmp) / f"fleet-{n}.toml"),
                )
                for n in args.layers.split(",")
            ]
        for tag, fleet in fleets:
            for per in args.bridges_per_process.split(","):
                doc = run_up(fleet, args.coverage_s, per, Path(tmp) / f"up-{tag}{per}.json")
                print("\n".join(report(doc, per)) + "\n", flush=True)
                results[f"{tag}{per}"] = {
                    "agents": len(doc["agents"]),
                    "bridges": doc["processes"]["bridges"],
                    "sitl": doc["processes"].get("sitl"),
                    "resources": doc["resources"],
                    "flight": doc["flight"],
                }
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
