"""Benchmark of a bridge process as a companion computer starts it: how soon it is ready and
how much memory it holds once it has its mission, with 1 and 4 bridges per process and each
weight solver (``--weight-solver closed``, the default, and ``osqp``).

A Zenoh router (``gcs router``) and this script, standing in for the ground station's mission
(a queryable and one publication of the default mission in its coverage phase), are all that
run; no vehicle answers, which a bridge does not need to take its mission. It prints:

* ready: wall seconds from the process's start to its "bridging agents" log line (imports,
  fleet file, Zenoh session open);
* mission: to its first "mission ..." line (the follower laws built);
* RSS MB with the mission, and whether scipy, osqp or matplotlib is mapped into the process.

Run: ``python -m bench.bench_bridge [--fleet F] [--repeat N] [--json PATH]``; about 30 s.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

from bench.benchutil import machine_info, progress, stop_process

REPO = Path(__file__).resolve().parent.parent
#: The issue's goals for one bridge process.
GOAL_READY_S = 0.3
GOAL_RSS_MB = 60.0
#: First followers of the default mission: the bridges each process runs.
FIRST_FOLLOWER = 21


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _fleet_copy(base: Path, out: Path) -> Path:
    """``base`` with its router on a free loopback port."""
    port = _free_port()
    text, count = re.subn(
        r'(?m)^router\s*=\s*"tcp/127\.0\.0\.1:\d+"', f'router = "tcp/127.0.0.1:{port}"', base.read_text()
    )
    if count != 1:
        raise SystemExit(f"bench: no loopback router line in {base}")
    out.write_text(text)
    return out


class _Lines:
    """The lines a child writes, with the wall time each arrived, read on a thread."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[tuple[float, str]] = []
        self._thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._thread.start()

    def _read(self, proc: subprocess.Popen) -> None:
        for raw in proc.stdout:
            self.lines.append((time.perf_counter(), raw.decode(errors="replace")))

    def wait_for(self, needle: str, timeout_s: float) -> float | None:
        end = time.perf_counter() + timeout_s
        while time.perf_counter() < end:
            for t, line in self.lines:
                if needle in line:
                    return t
            time.sleep(0.005)
        return None


def _mapped(pid: int) -> set[str]:
    """The heavy packages mapped into process ``pid``."""
    found = set()
    try:
        text = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return found
    for name in ("scipy", "osqp", "matplotlib"):
        if f"/{name}/" in text or f"/{name}." in text:
            found.add(name)
    return found


def one_process(fleet: Path, count: int, solver: str) -> dict:
    """Start one bridge process of ``count`` bridges; its ready and mission times and RSS."""
    ids = f"{FIRST_FOLLOWER}-{FIRST_FOLLOWER + count - 1}" if count > 1 else str(FIRST_FOLLOWER)
    cmd = [
        sys.executable,
        "-m",
        "agent_bridge",
        "--fleet",
        str(fleet),
        "--ids",
        ids,
        "--weight-solver",
        solver,
    ]
    started = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    lines = _Lines(proc)
    try:
        ready = lines.wait_for("bridging agent", 20.0)
        ready_rss_mb = psutil.Process(proc.pid).memory_info().rss / 2**20 if proc.poll() is None else None
        mission = lines.wait_for("mission ", 20.0)
        time.sleep(1.0)  # the laws built and a few ticks run
        rss_mb = psutil.Process(proc.pid).memory_info().rss / 2**20 if proc.poll() is None else None
        mapped = sorted(_mapped(proc.pid))
    finally:
        stop_process(proc)
    if ready is None or mission is None:
        tail = "".join(line for _, line in lines.lines[-20:])
        raise SystemExit(f"bench: the bridge process did not get ready or take its mission:\n{tail}")
    return {
        "bridges": count,
        "solver": solver,
        "ready_s": ready - started,
        "mission_s": mission - started,
        "ready_rss_mb": ready_rss_mb,
        "rss_mb": rss_mb,
        "rss_mb_per_bridge": None if rss_mb is None else rss_mb / count,
        "loaded": mapped,
    }


def _serve_mission(fleet_path: Path, stop: threading.Event) -> None:
    """What the bridges need of a gcs: the mission, answered and published every 0.5 s."""
    from fleet import keys
    from fleet.fleetfile import load
    from fleet.zsession import open_client
    from gcs.mission import mission_for

    fleet = load(fleet_path)
    payload = mission_for(fleet, 1, "coverage").encode()
    session = open_client(fleet.zenoh.router, None, 30.0)
    queryable = session.declare_queryable(
        keys.mission(fleet.name), lambda q: q.reply(keys.mission(fleet.name), payload)
    )
    try:
        while not stop.wait(0.5):
            session.put(keys.mission(fleet.name), payload)
    finally:
        queryable.undeclare()
        session.close()


def report(doc: dict) -> list[str]:
    """The markdown table of a run (medians of ``doc["repeat"]`` processes per row)."""
    lines = [
        "| bridges | --weight-solver | ready s | mission s | RSS MB ready | RSS MB | RSS MB / bridge | scipy loaded |",
        "|---:|---|---:|---:|---:|---:|---:|---|",
    ]
    for row in doc["table"]:
        lines.append(
            f"| {row['bridges']} | {row['solver']} | {row['ready_s']:.2f} | {row['mission_s']:.2f} | "
            f"{row['ready_rss_mb']:.0f} | {row['rss_mb']:.0f} | {row['rss_mb'] / row['bridges']:.1f} | "
            f"{', '.join(row['loaded']) or 'no'} |"
        )
    one = next(r for r in doc["table"] if r["bridges"] == 1 and r["solver"] == "closed")
    verdict = "PASS" if one["ready_s"] <= GOAL_READY_S and one["rss_mb"] <= GOAL_RSS_MB else "MISS"
    return [
        *lines,
        "",
        f"goal (one bridge, the default solver): ready <= {GOAL_READY_S} s and <= {GOAL_RSS_MB:.0f} MB: "
        f"{verdict} ({one['ready_s']:.2f} s, {one['rss_mb']:.0f} MB); medians of {doc['repeat']} processes each",
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fleet", type=Path, default=REPO / "deploy" / "fleet.toml")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each configuration (default 3)")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-bridge-") as tmp:
        fleet = _fleet_copy(args.fleet, Path(tmp) / "fleet.toml")
        router = subprocess.Popen(
            [sys.executable, "-m", "gcs", "router", "--fleet", str(fleet)],
            cwd=REPO,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        stop = threading.Event()
        server = threading.Thread(target=_serve_mission, args=(fleet, stop), daemon=True)
        runs = []
        try:
            time.sleep(1.0)
            server.start()
            time.sleep(1.0)
            progress("a first process, not counted (the router's and the disk's caches)")
            one_process(fleet, 1, "closed")
            for count in (1, 4):
                for solver in ("closed", "osqp"):
                    for _ in range(args.repeat):
                        progress(f"{count} bridge(s), --weight-solver {solver}")
                        runs.append(one_process(fleet, count, solver))
        except KeyboardInterrupt:
            print("bench: interrupted", file=sys.stderr)
            return 130
        finally:
            stop.set()
            server.join(5.0)
            os.kill(router.pid, signal.SIGTERM)
            router.wait(10)
    table = []
    for count in (1, 4):
        for solver in ("closed", "osqp"):
            mine = [r for r in runs if r["bridges"] == count and r["solver"] == solver]
            keys = ("ready_s", "mission_s", "ready_rss_mb", "rss_mb")
            med = {k: sorted(r[k] for r in mine)[len(mine) // 2] for k in keys}
            loaded = sorted({x for r in mine for x in r["loaded"]})
            table.append({"bridges": count, "solver": solver, **med, "loaded": loaded})
    doc = {"machine": machine_info(), "repeat": args.repeat, "table": table, "runs": runs}
    print("\n".join(report(doc)))
    if args.json is not None:
        args.json.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
