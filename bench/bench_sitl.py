"""Benchmark of the sitl process: vehicles per core in real time, CPU per vehicle, command
round trip and world-query latency.

For each fleet size a real ``sitl`` process runs on loopback while this script plays one
ground-station client per vehicle (heartbeats, LOCAL_POSITION_NED requested at 10 Hz). Capacity
is measured by running the sitl flat out (``--speedup 100``: it steps as fast as it can) and
reading the simulated time it achieved; CPU per vehicle at real time from ``/proc``.

Run: ``python -m bench.bench_sitl [--quick] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import selectors
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import zenoh
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fleet import keys
from fleet.codecs import ZoneQuery
from fleet.mavlink import MavLink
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


class Clients:
    """One UDP ground-station client per vehicle, all in this process on one selector."""

    def __init__(self, base_port: int, count: int) -> None:
        self.sel = selectors.DefaultSelector()
        self.socks = []
        self.links = []
        self.counts = np.zeros(count, dtype=np.int64)
        self.boot_ms = np.zeros(count, dtype=np.int64)
        self.acks: dict[int, float] = {}
        for k in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self.sel.register(s, selectors.EVENT_READ, k)
            self.socks.append((s, ("127.0.0.1", base_port + k)))
            self.links.append(MavLink(255, 190))

    def send(self, k: int, msg) -> None:
        s, addr = self.socks[k]
        s.sendto(self.links[k].pack(msg), addr)

    def heartbeat_all(self) -> None:
        for k in range(len(self.socks)):
            self.send(k, M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def request_lpn(self, rate_hz: float) -> None:
        for k in range(len(self.socks)):
            self.send(
                k,
                M.MAVLink_command_long_message(
                    0, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32, 1e6 / rate_hz, 0, 0, 0, 0, 0
                ),
            )

    def pump(self, duration_s: float) -> None:
        end = time.monotonic() + duration_s
        last_hb = 0.0
        while time.monotonic() < end:
            if time.monotonic() - last_hb > 1.0:
                self.heartbeat_all()
                last_hb = time.monotonic()
            for key, _ in self.sel.select(0.05):
                k = key.data
                s = key.fileobj
                while True:
                    try:
                        data = s.recv(65535)
                    except BlockingIOError:
                        break
                    for msg in self.links[k].feed(data):
                        kind = msg.get_type()
                        if kind == "LOCAL_POSITION_NED":
                            self.counts[k] += 1
                            self.boot_ms[k] = max(self.boot_ms[k], msg.time_boot_ms)
                        elif kind == "COMMAND_ACK" and msg.command == M.MAV_CMD_REQUEST_MESSAGE:
                            self.acks[k] = time.perf_counter()

    def close(self) -> None:
        for s, _ in self.socks:
            s.close()
        self.sel.close()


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


def bench_size(tmp: Path, sides: int, layers: int, window_s: float) -> SizeResult:
    n = sides + 1 + sides * (3**layers - 1) // 2
    base = 30000
    fleet = fleet_file(tmp / f"fleet_{n}.toml", sides, layers, base, 1)
    progress(f"{n} vehicles: flat out (--speedup 100), clients at 10 Hz")
    log = tmp / f"flat_{n}.log"
    proc = start_sitl(fleet, 100.0, log, world=False)
    clients = Clients(base, n)
    try:
        time.sleep(1.5 + n / 500)
        clients.heartbeat_all()
        clients.request_lpn(10.0)
        clients.pump(1.0)
        sim0 = int(clients.boot_ms.max())
        wall0 = time.monotonic()
        clients.pump(window_s)
        wall = time.monotonic() - wall0
        sim = (int(clients.boot_ms.max()) - sim0) / 1000.0
    finally:
        stop(proc)
        clients.close()
    # simulated seconds per wall second, read off the vehicles' own time_boot_ms
    flat_factor = sim / wall
    progress(f"{n} vehicles: real time, CPU and telemetry rate")
    log = tmp / f"rt_{n}.log"
    proc = start_sitl(fleet, 1.0, log, world=False)
    clients = Clients(base, n)
    try:
        time.sleep(1.5 + n / 500)
        clients.heartbeat_all()
        clients.request_lpn(10.0)
        clients.pump(1.0)
        before = clients.counts.copy()
        cpu0 = cpu_seconds(proc.pid)
        t0 = time.monotonic()
        clients.pump(window_s)
        elapsed = time.monotonic() - t0
        cpu = cpu_seconds(proc.pid) - cpu0
        got = clients.counts - before
    finally:
        stop(proc)
        clients.close()
    rate = float(got.mean() / elapsed)
    missed = float(max(0.0, 1.0 - got.sum() / (10.0 * elapsed * n)) * 100)
    cpu_frac = cpu / elapsed
    return SizeResult(
        vehicles=n,
        real_time_factor_flat_out=round(flat_factor, 2),
        vehicles_per_core_real_time=round(n * min(flat_factor, 1.0 / max(cpu_frac, 1e-9)), 0),
        cpu_per_vehicle_pct=round(100 * cpu_frac / n, 3),
        lpn_rate_hz=round(rate, 2),
        lpn_missed_pct=round(missed, 2),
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
    parser.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    args = parser.parse_args(argv)
    sizes = [(4, 3)] if args.quick else [(4, 3), (4, 5), (8, 5)]
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        results = [bench_size(tmp, s, layers, args.window_s) for s, layers in sizes]
        latency = bench_latency(tmp, 200 if args.quick else 1000)
    print("sitl benchmark")
    print(f"  date     {time.strftime('%Y-%m-%dT%H:%M:%S%z')}")
    print(f"  machine  {platform.platform()}, {os.cpu_count()} cores; python {platform.python_version()}")
    print("  physics  quad14 at 100 Hz; one client per vehicle, LOCAL_POSITION_NED requested at 10 Hz")
    print()
    print(
        f"{'vehicles':>9}  {'flat-out x real time':>20}  {'vehicles/core @1x':>17}  {'CPU/vehicle @1x':>15}  {'LPN rate':>9}  {'LPN missed':>10}"
    )
    for r in results:
        print(
            f"{r.vehicles:>9}  {r.real_time_factor_flat_out:>20.2f}  {r.vehicles_per_core_real_time:>17.0f}  "
            f"{r.cpu_per_vehicle_pct:>14.3f}%  {r.lpn_rate_hz:>7.2f}Hz  {r.lpn_missed_pct:>9.2f}%"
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
