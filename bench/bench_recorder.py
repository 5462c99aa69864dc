"""Benchmark of the flight recorder (gcs/recorder.py) and the log review (gcs/logreview.py).

The traffic is the live 57-agent fleet's (the default mission, deploy/fleet.toml), as the gcs
daemon records it: every agent's state at 20 Hz and coverage at 5 Hz (the bridges publish
coverage every 4th tick), every vehicle's MAVLink telemetry at ~15 messages/s (LOCAL_POSITION_NED
5, ATTITUDE 4, GLOBAL_POSITION_INT 2, HEARTBEAT 1, SYS_STATUS 1, VFR_HUD 1, BATTERY_STATUS 0.5,
POSITION_TARGET_LOCAL_NED 0.5), fleet snapshots at 10 Hz (the 3-D scene and frame transforms; 2 Hz
LocationFix per vehicle), the mission, the plan and the ground-truth targets at the start, an
event every 10 s. Messages are built ahead (a pool per agent), so the timings are the recorder's.

It measures (``time.perf_counter`` and ``time.process_time``, which counts the recorder's flush
thread too):

* sustained write throughput: the traffic written as fast as the recorder takes it (log time runs
  ahead of the wall clock) until the file reaches ``--size-mb``: messages/s, MB/s, CPU;
* CPU at the live rate: the same traffic paced to the wall clock for ``--live-s`` seconds, as a
  percentage of one core;
* file size per agent-minute, from the paced run's log;
* ``gcs log summary`` time per GB: the summary document of the fast run's log (load + metrics),
  extrapolated linearly to 1 GB.

Run: ``python -m bench.bench_recorder [--quick] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from bench.fleets import fleet_with_layers
from fleet.codecs import AgentState, Coverage
from fleet.fleetfile import Fleet, load
from gcs import logreview
from gcs.offline import make_plan
from gcs.recorder import FlightRecorder, dry_run_mission

STATE_HZ = 20.0
COVERAGE_EVERY = 4  # coverage every 4th state tick: 5 Hz
SNAPSHOT_HZ = 10.0
#: MAVLink telemetry per vehicle: (message, Hz); about 15 messages/s.
TELEMETRY = (
    ("LOCAL_POSITION_NED", 5.0),
    ("ATTITUDE", 4.0),
    ("GLOBAL_POSITION_INT", 2.0),
    ("HEARTBEAT", 1.0),
    ("SYS_STATUS", 1.0),
    ("VFR_HUD", 1.0),
    ("BATTERY_STATUS", 0.5),
    ("POSITION_TARGET_LOCAL_NED", 0.5),
)
POOL = 16  # prebuilt variants of each message per agent

_STARTED = time.perf_counter()


def _telemetry(name: str, k: int):
    """Variant ``k`` of one telemetry message."""
    f = 0.01 * k
    if name == "LOCAL_POSITION_NED":
        return mav.MAVLink_local_position_ned_message(k, 1 + f, 2, -10, 0.1, 0.2, 0)
    if name == "ATTITUDE":
        return mav.MAVLink_attitude_message(k, 0.01, -0.02, 1.5 + f, 0, 0, 0)
    if name == "GLOBAL_POSITION_INT":
        return mav.MAVLink_global_position_int_message(
            k, -353632610 + k, 1491652300 + k, 594000, 10000, 5, -3, 0, 900
        )
    if name == "HEARTBEAT":
        return mav.MAVLink_heartbeat_message(2, 3, 217, 4, 4, 3)
    if name == "SYS_STATUS":
        return mav.MAVLink_sys_status_message(0, 0, 0, 500, 12600, 1000, 87, 0, 0, 0, 0, 0, 0)
    if name == "VFR_HUD":
        return mav.MAVLink_vfr_hud_message(1.0, 1.0, 90, 40, 10.0, 0.0)
    if name == "BATTERY_STATUS":
        return mav.MAVLink_battery_status_message(
            0, 0, 0, 2500, [4200] * 3 + [65535] * 7, 1000, 100, -1, 87, 0, 0, [0] * 4, 0, 0
        )
    return mav.MAVLink_position_target_local_ned_message(
        k, 1, 0b110111111000, 1 + f, 2, -10, 0, 0, 0, 0, 0, 0, 0, 0
    )


def _mavlink_pool(n: int) -> dict[str, list[list]]:
    """Parsed telemetry messages (with headers) per type, ``POOL`` per vehicle."""
    out: dict[str, list[list]] = {name: [] for name, _ in TELEMETRY}
    rx = mav.MAVLink(None, 255, 190)
    for a in range(1, n + 1):
        link = mav.MAVLink(None, a, 1)
        for name in out:
            out[name].append([rx.parse_buffer(_telemetry(name, k).pack(link))[0] for k in range(POOL)])
    return out


@dataclass
class Traffic:
    """The live fleet's traffic, one state tick (50 ms of log time) at a time."""

    fleet: Fleet
    n: int
    states: list[list[AgentState]]
    coverage: list[list[Coverage]]
    telemetry: dict[str, list[list]]
    positions: list[np.ndarray]

    @staticmethod
    def build(fleet: Fleet) -> Traffic:
        net = fleet.network
        n = net.n_agents
        rng = np.random.default_rng(7)
        start = fleet.spawn_positions()
        targets = fleet.targets()
        plan, _ = make_plan(fleet, targets)
        desired = plan.desired_positions
        states, cov, positions = [], [], []
        for k in range(POOL):
            frac = k / POOL
            pos = start + (desired - start) * frac + rng.normal(0, 0.01, start.shape)
            positions.append(pos)
            states.append(
                [
                    AgentState(a, 1, 0.0, 1.7e9, tuple(pos[a - 1]), (0.5, -0.2, 0.0), "active")
                    for a in range(1, n + 1)
                ]
            )
            row = []
            for a in range(1, n + 1):
                nbrs = net.neighbours_of(a)
                w = rng.dirichlet(np.ones(len(nbrs))) if nbrs else []
                row.append(
                    Coverage(
                        a, 0.0, dict(zip(nbrs, map(float, w), strict=True)), 12, "ok" if nbrs else "leader",
                        tuple(desired[a - 1]), "active", 1.2,
                    )
                )  # fmt: skip
            cov.append(row)
        return Traffic(fleet, n, states, cov, _mavlink_pool(n), positions)

    def start(self, rec: FlightRecorder) -> None:
        targets = self.fleet.targets()
        plan, _ = make_plan(self.fleet, targets)
        rec.mission(0, dry_run_mission(self.fleet, phase="standby"))
        rec.plan(0, plan, targets)
        rec.mission(0, dry_run_mission(self.fleet))

    def tick(self, rec: FlightRecorder, k: int) -> None:
        """State tick ``k`` (log time ``k / STATE_HZ``): everything due in its 50 ms."""
        t_ns = round(k * 1e9 / STATE_HZ)
        v = k % POOL
        for s in self.states[v]:
            rec.agent_state(t_ns, s)
        phase = k % COVERAGE_EVERY
        for c in self.coverage[v][phase::COVERAGE_EVERY]:
            rec.coverage(t_ns, c)
        for name, hz in TELEMETRY:
            every = STATE_HZ / hz
            per_tick = max(1, round(hz / STATE_HZ)) if hz >= STATE_HZ else 1
            # spread each stream over the tick phases so the load is even
            for a in range(self.n):
                if (k + a) % round(every) == 0:
                    for _ in range(per_tick):
                        rec.mavlink(t_ns, a + 1, self.telemetry[name][a][v])
        if k % round(STATE_HZ / SNAPSHOT_HZ) == 0:
            pos = self.positions[v]
            rec.fleet_snapshot(t_ns, pos, pos + 0.1)
        if k % round(10 * STATE_HZ) == 0:
            rec.event(t_ns, "status", f"tick {k}")


def sustained(traffic: Traffic, path: Path, size_mb: float) -> dict:
    """Write as fast as possible until the file reaches ``size_mb``."""
    cpu0, wall0 = time.process_time(), time.perf_counter()
    with FlightRecorder(path, traffic.fleet, source="live") as rec:
        traffic.start(rec)
        k = 0
        limit = size_mb * 1e6
        while True:
            traffic.tick(rec, k)
            k += 1
            if k % 200 == 0 and rec.stats()["bytes"] >= limit:
                break
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    st = rec.stats()
    return {
        "messages": st["messages"],
        "bytes": st["bytes"],
        "log_s": k / STATE_HZ,
        "wall_s": wall,
        "messages_per_s": st["messages"] / wall,
        "mb_per_s": st["bytes"] / 1e6 / wall,
        "cpu_s": cpu,
        "cpu_fraction": cpu / wall,
        "messages_per_cpu_s": st["messages"] / cpu,
        "dropped": st["dropped"],
    }


def live_rate(traffic: Traffic, path: Path, seconds: float) -> dict:
    """The traffic paced to the wall clock for ``seconds``: the recorder's share of a core."""
    ticks = round(seconds * STATE_HZ)
    with FlightRecorder(path, traffic.fleet, source="live") as rec:
        traffic.start(rec)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        for k in range(ticks):
            traffic.tick(rec, k)
            delay = wall0 + (k + 1) / STATE_HZ - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        cpu = time.process_time() - cpu0
        wall = time.perf_counter() - wall0
        msgs = rec.stats()["messages"]
    size = path.stat().st_size
    minutes = ticks / STATE_HZ / 60.0
    return {
        "log_s": ticks / STATE_HZ,
        "messages": msgs,
        "messages_per_s": msgs / wall,
        "cpu_fraction_of_core": cpu / wall,
        "bytes": size,
        "bytes_per_agent_minute": size / (traffic.n * minutes),
        "mb_per_hour": size / minutes * 60 / 1e6,
        "wall_s": wall,
    }


def summary_speed(path: Path) -> dict:
    wall0, cpu0 = time.perf_counter(), time.process_time()
    log = logreview.load(path)
    loaded = time.perf_counter() - wall0
    doc = logreview.summary_document(log)
    wall = time.perf_counter() - wall0
    size = path.stat().st_size
    return {
        "bytes": size,
        "messages": log.scan.messages,
        "load_s": loaded,
        "summary_s": wall,
        "cpu_s": time.process_time() - cpu0,
        "s_per_gb": wall / (size / 1e9),
        "cpu_s_per_gb": (time.process_time() - cpu0) / (size / 1e9),
        "messages_per_s": log.scan.messages / wall,
        "converged_0p1_s": doc["flight"].get("converged_0p1_s"),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller file, shorter paced run (~30 s in all)")
    ap.add_argument(
        "--size-mb", type=float, default=None, help="size of the fast-written log (default 150, quick 15)"
    )
    ap.add_argument(
        "--live-s", type=float, default=None, help="seconds of paced recording (default 30, quick 8)"
    )
    ap.add_argument(
        "--layers", type=int, default=None, help="the default mission with this many layers (3: 57 agents)"
    )
    ap.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    args = ap.parse_args(argv)
    size_mb = args.size_mb or (15.0 if args.quick else 150.0)
    live_s = args.live_s or (8.0 if args.quick else 30.0)
    fleet = load()
    if args.layers is not None:
        fleet = load(fleet_with_layers(fleet.path, args.layers, Path(tempfile.mkdtemp()) / "fleet.toml"))
    print(
        f"bench_recorder: {platform.python_version()}, {platform.machine()}, mission {fleet.name} "
        f"({fleet.network.n_agents} agents); traffic per log second: {fleet.network.n_agents} x (state {STATE_HZ:g} Hz + "
        f"coverage {STATE_HZ / COVERAGE_EVERY:g} Hz + MAVLink {sum(h for _, h in TELEMETRY):g} msg/s) + snapshots "
        f"{SNAPSHOT_HZ:g} Hz",
        flush=True,
    )
    traffic = Traffic.build(fleet)
    results: dict = {"agents": traffic.n}
    with tempfile.TemporaryDirectory(prefix="bench_recorder.") as tmp:
        fast = Path(tmp) / "fast.mcap"
        r = results["sustained"] = sustained(traffic, fast, size_mb)
        print(
            f"sustained write: {r['messages_per_s']:,.0f} messages/s ({r['mb_per_s']:.2f} MB/s on disk, "
            f"{r['cpu_fraction'] * 100:.0f}% of a core; {r['messages_per_cpu_s']:,.0f} messages per CPU-second), "
            f"{r['messages']:,} messages = {r['log_s']:.0f} s of live "
            f"traffic in {r['wall_s']:.1f} s ({r['log_s'] / r['wall_s']:.1f}x real time), {r['bytes'] / 1e6:.1f} MB, "
            f"dropped {r['dropped']}",
            flush=True,
        )
        r = results["live"] = live_rate(traffic, Path(tmp) / "live.mcap", live_s)
        print(
            f"live rate of {traffic.n} agents: {r['messages_per_s']:,.0f} messages/s, recorder CPU {r['cpu_fraction_of_core'] * 100:.1f}% "
            f"of one core over {r['log_s']:.0f} s",
            flush=True,
        )
        print(
            f"file size: {r['bytes_per_agent_minute'] / 1e3:.1f} kB per agent-minute "
            f"({r['mb_per_hour']:.0f} MB per hour of the {traffic.n}-agent fleet)",
            flush=True,
        )
        r = results["summary"] = summary_speed(fast)
        print(
            f"gcs log summary: {r['summary_s']:.1f} s for {r['bytes'] / 1e6:.1f} MB ({r['messages']:,} messages; "
            f"load {r['load_s']:.1f} s) -> {r['s_per_gb']:.0f} s per GB, {r['cpu_s_per_gb']:.0f} CPU-s per GB "
            f"({r['messages_per_s']:,.0f} messages/s)",
            flush=True,
        )
    load1 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"bench_recorder: done in {time.perf_counter() - _STARTED:.0f} s (load average {load1:.1f} on {os.cpu_count()} CPUs)"
    )
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
