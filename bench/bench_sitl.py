"""Benchmark of the sitl process: vehicles per core in real time, CPU per vehicle, command
round trip and world-query latency, each fleet size against the limit measured in the same run.

For each fleet size a real ``sitl`` process runs on loopback while this script plays one
ground-station client per vehicle, as users run it: every vehicle is put in GUIDED, armed and
taken off to 5 m; then each client sends SET_POSITION_TARGET_LOCAL_NED at 10 Hz (a slow 2 m
circle around its hover point) and heartbeats at 1 Hz while reading LOCAL_POSITION_NED at
10 Hz. All clients share one selector loop with pre-packed messages; their CPU is reported.
Capacity is measured by running the sitl flat out (``--speedup 100``: it steps as fast as it
can) and reading the simulated time it achieved; CPU per vehicle at real time from ``/proc``.

The limit (:func:`bench_limit`) is the least a sitl must do per vehicle: parse the incoming
targets and heartbeats (pymavlink), step vectorized physics (the sitl's own quad14 at 100 Hz,
all vehicles at once) and send LOCAL_POSITION_NED at 10 Hz over UDP; "sitl / limit" is the
ratio of the two CPU costs per vehicle-second.

Run: ``python -m bench.bench_sitl [--quick] [--vehicles 57,489] [--json PATH]``.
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
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import zenoh
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bench.sitllimit import RATE_HZ, TAKEOFF_M, Clients, bench_limit
from fleet import keys
from fleet.codecs import ZoneQuery
from fleet.zsession import client_config, router_config

M = mavlink2
REPO = Path(__file__).resolve().parent.parent
CLK_TCK = os.sysconf("SC_CLK_TCK")


@dataclass
class SizeResult:
    vehicles: int
    real_time_factor_flat_out: float
    vehicles_per_core_real_time: float
    cpu_per_vehicle_pct: float
    lpn_rate_hz: float
    lpn_missed_pct: float
    #: vehicles that took off and were flying when measured (the others got targets on the ground)
    flying: int = 0
    #: SET_POSITION_TARGET_LOCAL_NED sent per vehicle per wall second (real-time run)
    targets_hz: float = 0.0
    #: the sitl's CPU per simulated vehicle-second in the real-time run (its own time_boot_ms), µs
    sitl_us_per_vehicle_s: float = 0.0
    #: the limit (bare pymavlink + UDP loop, the sitl's own vectorized physics), same run
    limit_us_per_vehicle_s: float = 0.0
    limit_vehicles_per_core: float = 0.0
    #: sitl CPU per vehicle-second / limit CPU per vehicle-second (1.0: at the limit)
    ratio_to_limit: float = 0.0
    #: vehicles_per_core_real_time / limit_vehicles_per_core
    vehicles_per_core_ratio: float = 0.0
    #: this script's own CPU (all clients, one selector loop) in the real-time run, % of a core
    client_cpu_pct: float = 0.0


#: fleet sizes this script knows: vehicles -> (polygon sides, layers)
SIZES = {57: (4, 3), 489: (4, 5), 977: (8, 5)}


def progress(text: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def polygon(sides: int, radius_m: float = 50.0) -> list[list[float]]:
    angles = np.linspace(0.0, 2 * np.pi, sides, endpoint=False) + np.pi / sides
    return [[round(radius_m * float(np.cos(a)), 6), round(radius_m * float(np.sin(a)), 6)] for a in angles]


def fleet_file(path: Path, sides: int, layers: int, base_port: int, router_port: int) -> Path:
    path.write_text(
        f"""
[fleet]
name = "bench"
[mission]
boundary = {json.dumps(polygon(sides))}
core = [0.0, 0.0]
layers = {layers}
[vehicles]
mavlink_base_port = {base_port}
mavlink_port_stride = 1
spacing_m = 3.0
[zenoh]
router = "tcp/127.0.0.1:{router_port}"
"""
    )
    return path


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def start_sitl(fleet: Path, speedup: float, log: Path, world: bool) -> subprocess.Popen:
    args = [sys.executable, "-m", "sitl.cli", "--fleet", str(fleet), "--speedup", str(speedup)]
    if not world:
        args.append("--no-world")
    return subprocess.Popen(args, cwd=REPO, stdout=log.open("wb"), stderr=subprocess.STDOUT)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _run(fleet: Path, base: int, n: int, speedup: float, log: Path, window_s: float):
    """Start a sitl, fly its vehicles with clients, measure for window_s. Returns the figures."""
    proc = start_sitl(fleet, speedup, log, world=False)
    clients = Clients(base, n)
    try:
        time.sleep(1.5 + n / 500)
        clients.heartbeat_all()
        clients.request_lpn(10.0)
        flying = clients.fly(TAKEOFF_M, timeout_s=30.0)
        clients.pump(1.0)
        before = clients.counts.copy()
        sent0 = clients.targets_sent
        sim0 = int(clients.boot_ms.max())
        cpu0, own0 = cpu_seconds(proc.pid), time.process_time()
        t0 = time.monotonic()
        clients.pump(window_s)
        elapsed = time.monotonic() - t0
        cpu, own = cpu_seconds(proc.pid) - cpu0, time.process_time() - own0
        sim = (int(clients.boot_ms.max()) - sim0) / 1000.0
        got = clients.counts - before
        sent = clients.targets_sent - sent0
    finally:
        stop(proc)
        clients.close()
    return {
        "flying": flying,
        "elapsed": elapsed,
        "cpu": cpu,
        "own": own,
        "sim": sim,
        "got": got,
        "targets_hz": sent / n / elapsed,
    }


def bench_size(tmp: Path, sides: int, layers: int, window_s: float) -> SizeResult:
    n = sides + 1 + sides * (3**layers - 1) // 2
    base = 30000
    fleet = fleet_file(tmp / f"fleet_{n}.toml", sides, layers, base, 1)
    progress(f"{n} vehicles: limit (bare pymavlink + UDP loop, vectorized quad14)")
    limit_us = bench_limit(fleet)
    progress(f"{n} vehicles: flat out (--speedup 100), flying, 10 Hz targets and positions")
    flat = _run(fleet, base, n, 100.0, tmp / f"flat_{n}.log", window_s)
    # simulated seconds per wall second, read off the vehicles' own time_boot_ms
    flat_factor = flat["sim"] / flat["elapsed"]
    progress(f"{n} vehicles: real time, CPU and telemetry rate")
    rt = _run(fleet, base, n, 1.0, tmp / f"rt_{n}.log", window_s)
    elapsed, got = rt["elapsed"], rt["got"]
    rate = float(got.mean() / elapsed)
    missed = float(max(0.0, 1.0 - got.sum() / (10.0 * elapsed * n)) * 100)
    cpu_frac = rt["cpu"] / elapsed
    # per simulated vehicle-second: a sitl that falls behind real time does less per wall second
    sitl_us = 1e6 * rt["cpu"] / (n * max(rt["sim"], 1e-9))
    per_core = n * min(flat_factor, 1.0 / max(cpu_frac, 1e-9))
    limit_per_core = 1e6 / limit_us
    return SizeResult(
        vehicles=n,
        real_time_factor_flat_out=round(flat_factor, 2),
        vehicles_per_core_real_time=round(per_core, 0),
        cpu_per_vehicle_pct=round(100 * cpu_frac / n, 3),
        lpn_rate_hz=round(rate, 2),
        lpn_missed_pct=round(missed, 2),
        flying=min(flat["flying"], rt["flying"]),
        targets_hz=round(rt["targets_hz"], 2),
        sitl_us_per_vehicle_s=round(sitl_us, 1),
        limit_us_per_vehicle_s=round(limit_us, 1),
        limit_vehicles_per_core=round(limit_per_core, 0),
        ratio_to_limit=round(sitl_us / limit_us, 2),
        vehicles_per_core_ratio=round(per_core / limit_per_core, 3),
        client_cpu_pct=round(100 * rt["own"] / elapsed, 1),
    )


def bench_latency(tmp: Path, samples: int) -> dict:
    router_port = 17800 + os.getpid() % 100
    endpoint = f"tcp/127.0.0.1:{router_port}"
    fleet = fleet_file(tmp / "fleet_latency.toml", 4, 3, 31000, router_port)
    router = zenoh.open(router_config([endpoint]))
    log = tmp / "latency.log"
    proc = start_sitl(fleet, 1.0, log, world=True)
    clients = Clients(31000, 1)
    out: dict = {}
    try:
        session = zenoh.open(client_config(endpoint))
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if any(
                r.ok is not None for r in session.liveliness().get(keys.alive("bench", "sitl"), timeout=1.0)
            ):
                break
        clients.heartbeat_all()
        clients.pump(0.5)
        rtt = []
        for _ in range(samples):
            sent = time.perf_counter()
            clients.acks.pop(0, None)
            clients.send(
                0, M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
            )
            while 0 not in clients.acks and time.perf_counter() - sent < 1.0:
                clients.pump(0.0005)
            if 0 in clients.acks:
                rtt.append(clients.acks[0] - sent)
        out["command_rtt_ms"] = _pcts(rtt)
        zone = ZoneQuery(np.array([[0.0, 0.0], [30.0, -10.0], [10.0, 25.0]])).encode()
        lat = []
        key = keys.world_targets("bench")
        for _ in range(samples):
            t = time.perf_counter()
            replies = list(session.get(key, payload=zone, timeout=2.0))
            if replies and replies[0].ok is not None:
                lat.append(time.perf_counter() - t)
        out["world_query_ms"] = _pcts(lat)
        session.close()
    finally:
        stop(proc)
        clients.close()
        router.close()
    return out


def _pcts(values: list[float]) -> dict:
    if not values:
        return {"n": 0}
    ms = np.array(values) * 1e3
    return {
        "n": len(ms),
        "p50": round(float(np.percentile(ms, 50)), 3),
        "p99": round(float(np.percentile(ms, 99)), 3),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="only the 57-vehicle fleet and fewer samples")
    parser.add_argument(
        "--window-s", type=float, default=5.0, help="measurement window per run (default 5 s)"
    )
    parser.add_argument(
        "--vehicles",
        default=None,
        help=f"comma-separated fleet sizes out of {sorted(SIZES)} (default: all; --quick: 57)",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    args = parser.parse_args(argv)
    if args.vehicles:
        wanted = [int(v) for v in args.vehicles.split(",")]
        unknown = [v for v in wanted if v not in SIZES]
        if unknown:
            parser.error(f"unknown fleet sizes {unknown}; known: {sorted(SIZES)}")
        sizes = [SIZES[v] for v in wanted]
    else:
        sizes = [SIZES[57]] if args.quick else list(SIZES.values())
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        results = [bench_size(tmp, s, layers, args.window_s) for s, layers in sizes]
        latency = bench_latency(tmp, 200 if args.quick else 1000)
    print("sitl benchmark")
    print(f"  date     {time.strftime('%Y-%m-%dT%H:%M:%S%z')}")
    print(f"  machine  {platform.platform()}, {os.cpu_count()} cores; python {platform.python_version()}")
    print(
        f"  load     each vehicle flying at {TAKEOFF_M:g} m, its client sending SET_POSITION_TARGET_LOCAL_NED at 10 Hz"
    )
    print("           (a 2 m circle), heartbeats at 1 Hz, LOCAL_POSITION_NED requested at 10 Hz")
    print(f"  physics  quad14 at {RATE_HZ} Hz")
    print(
        "  limit    same run: pymavlink parse of the targets and heartbeats, vectorized quad14 at "
        f"{RATE_HZ} Hz, LOCAL_POSITION_NED packed and sent over UDP at 10 Hz"
    )
    print()
    print(
        f"{'vehicles':>9}  {'flying':>6}  {'flat-out x real time':>20}  {'vehicles/core @1x':>17}  "
        f"{'limit (vehicles/core, same run)':>31}  {'sitl / limit':>12}  {'CPU/vehicle @1x':>15}  "
        f"{'targets':>8}  {'LPN rate':>9}  {'LPN missed':>10}  {'client CPU':>10}"
    )
    for r in results:
        print(
            f"{r.vehicles:>9}  {r.flying:>6}  {r.real_time_factor_flat_out:>20.2f}  {r.vehicles_per_core_real_time:>17.0f}  "
            f"{r.limit_vehicles_per_core:>31.0f}  {r.ratio_to_limit:>11.2f}x  {r.cpu_per_vehicle_pct:>14.3f}%  "
            f"{r.targets_hz:>6.2f}Hz  {r.lpn_rate_hz:>7.2f}Hz  {r.lpn_missed_pct:>9.2f}%  {r.client_cpu_pct:>9.1f}%"
        )
    print(
        "\nCPU per simulated vehicle-second, sitl (--speedup 1 run) vs limit: "
        + "; ".join(
            f"{r.vehicles}: {r.sitl_us_per_vehicle_s:.0f} µs vs {r.limit_us_per_vehicle_s:.0f} µs"
            for r in results
        )
    )
    print(
        "sitl / limit is the ratio of those two; vehicles/core @1x over the limit's vehicles/core: "
        + ", ".join(f"{r.vehicles}: {r.vehicles_per_core_ratio:.3f}" for r in results)
    )
    goal = max((r.vehicles_per_core_real_time for r in results), default=0)
    print(
        f"\ngoal: 1,000 vehicles on one core in real time -> {'PASS' if goal >= 1000 else 'MISS'} ({goal:.0f})"
    )
    c, w = latency.get("command_rtt_ms", {}), latency.get("world_query_ms", {})
    print(
        f"command round trip (REQUEST_MESSAGE -> COMMAND_ACK): p50 {c.get('p50')} ms, p99 {c.get('p99')} ms ({c.get('n')} samples)"
    )
    print(
        f"world query (500 targets, one zone):                 p50 {w.get('p50')} ms, p99 {w.get('p99')} ms ({w.get('n')} samples)"
    )
    if args.json:
        args.json.write_text(
            json.dumps({"sizes": [asdict(r) for r in results], "latency": latency}, indent=1)
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
