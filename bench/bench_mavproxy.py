"""The gcs against MAVProxy, the ground station users already know, on the same sitl vehicles in
one run (issue 18, item 3; the goal: the gcs at <= 0.25x MAVProxy's CPU per vehicle).

A copy of the fleet file on free loopback ports is flown as ``gcs up`` flies it, from its pieces:
a Zenoh router, the sitl, the agent bridges (packed and niced as ``gcs up`` packs them) and
``gcs run --record`` (bring-up, supervision of every link and bridge, the MCAP log). MAVProxy
connects to the same vehicles at the same time, one ``--master=udpout:`` per vehicle, headless
(``--non-interactive``), with its default modules and its telemetry log, and by default
``--streamrate -1``: the sitl's stream rates are per vehicle, shared by its clients, and
MAVProxy's own requests (every stream at 4 Hz, every 15 s) would slow the fleet's 20 Hz
positions. Once the gcs says the fleet flies (stage ``flying``, phase ``coverage``) and
``--settle-s`` more have passed, both are measured over one window of ``--window-s``: CPU
(psutil user + system, with any children), peak RSS, and what each did (the gcs: links up,
MAVLink messages/s, MCAP growth; MAVProxy: vehicles heard, messages received and sent, from its
tlog). The router, sitl and bridges are not counted.

Run: ``python -m bench.bench_mavproxy [--mavproxy PATH] [--window-s 30] [--masters N] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

from bench.benchutil import progress, stop_process
from fleet import keys
from fleet.fleetfile import load
from fleet.fleetmodel import Fleet
from fleet.zsession import open_client
from gcs.supervisor import Supervisor
from gcs.up import BRIDGE_NICE, bridges_per_process

REPO = Path(__file__).resolve().parent.parent
MAVPROXY_VERSION = "1.8.75"
DEFAULT_VENV = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "covernet" / "mavproxy-venv"
GOAL_RATIO = 0.25


def mavproxy_launcher(given: str | None, venv: Path) -> Path:
    """``--mavproxy``, else ``$COVERNET_MAVPROXY``, else MAVProxy installed in ``venv`` as
    ``.ci/run`` installs it (what its console needs: no OpenCV, no VTK)."""
    if given or os.environ.get("COVERNET_MAVPROXY"):
        path = Path(given or os.environ["COVERNET_MAVPROXY"])
        if not os.access(path, os.X_OK):
            raise SystemExit(f"bench_mavproxy: {path} is not an executable MAVProxy launcher")
        return path
    if not (venv / ".covernet-complete").exists():
        progress(f"installing MAVProxy {MAVPROXY_VERSION} from PyPI into {venv}")
        pip = [str(venv / "bin" / "pip"), "install", "--quiet", "--disable-pip-version-check"]
        subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], check=True)
        subprocess.run([*pip, "--no-deps", f"MAVProxy=={MAVPROXY_VERSION}"], check=True)
        subprocess.run([*pip, "pymavlink", "pyserial", "defusedxml"], check=True)
        (venv / ".covernet-complete").write_text(MAVPROXY_VERSION + "\n")
    return venv / "bin" / "mavproxy.py"


def versions(launcher: Path) -> str:
    """MAVProxy's and its pymavlink's versions, asked of the launcher's own interpreter."""
    python = launcher.read_text(errors="replace").splitlines()[0].removeprefix("#!").strip()
    code = "import importlib.metadata as m; print(m.version('MAVProxy'), m.version('pymavlink'))"
    try:
        out = subprocess.run([python, "-c", code], capture_output=True, text=True, timeout=30).stdout.split()
        return f"MAVProxy {out[0]} (pymavlink {out[1]})"
    except (OSError, IndexError, subprocess.TimeoutExpired):
        return "MAVProxy (version unknown)"


def fleet_copy(src: Path, out: Path) -> Path:
    """``src`` with its vehicles and router on free loopback ports, all else the same."""
    count = len(load(src).vehicles)
    for base in range(21000, 32000 - 10 * count, 10 * count):  # below the ephemeral range
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
        try:
            for k, s in enumerate(socks):
                s.bind(("127.0.0.1", base + 10 * k))
            break
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    else:
        raise SystemExit("bench_mavproxy: no free UDP port range")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        router = s.getsockname()[1]
    text = re.sub(r"(?m)^mavlink_base_port\s*=.*$", f"mavlink_base_port = {base}", src.read_text())
    text = re.sub(r"(?m)^mavlink_port_stride\s*=.*$", "mavlink_port_stride = 10", text)
    text = re.sub(r"(?m)^router\s*=.*$", f'router = "tcp/127.0.0.1:{router}"', text)
    text = re.sub(r'(?m)^(targets\s*=\s*")([^"/][^"]*\.csv)"', lambda m: f'{m[1]}{src.parent / m[2]}"', text)
    out.write_text(text)
    return out


def busy_s() -> float:
    """CPU seconds the whole machine has spent busy (not idle, not waiting on I/O)."""
    t = psutil.cpu_times()
    return sum(t) - t.idle - getattr(t, "iowait", 0.0)


def tree_usage(proc: psutil.Process) -> tuple[float, int, int]:
    """CPU seconds (user + system), RSS bytes and process count of ``proc`` and its children."""
    cpu, rss, count = 0.0, 0, 0
    for p in [proc, *proc.children(recursive=True)]:
        try:
            t, m = p.cpu_times(), p.memory_info()
        except psutil.Error:
            continue
        cpu, rss, count = cpu + t.user + t.system, rss + m.rss, count + 1
    return cpu, rss, count


def tlog_counts(path: Path, t0: float, t1: float, own_system: int = 255) -> dict:
    """The messages of MAVProxy's telemetry log (8-byte big-endian µs, then the MAVLink frame)
    logged between wall times ``t0`` and ``t1``: received (any system but MAVProxy's) and sent."""
    data, i = path.read_bytes(), 0
    rx, tx, systems = 0, 0, set()
    while i + 16 <= len(data):
        stamp, magic, length = int.from_bytes(data[i : i + 8], "big") / 1e6, data[i + 8], data[i + 9]
        if magic == 0xFD:
            size, system = 12 + length + (13 if data[i + 10] & 1 else 0), data[i + 13]
        elif magic == 0xFE:
            size, system = 8 + length, data[i + 11]
        else:
            break  # a torn tail
        if t0 <= stamp <= t1 and system == own_system:
            tx += 1
        elif t0 <= stamp <= t1:
            rx += 1
            systems.add(system)
        i += 8 + size
    return {"received": rx, "sent": tx, "systems_heard": len(systems), "tlog_mb": len(data) / 2**20}


def start_fleet(kids: Supervisor, fleet: Fleet, record: Path) -> psutil.Process:
    """Router, sitl, bridges (as ``gcs up`` packs and nices them) and ``gcs run``; the gcs."""
    f, n = ["--fleet", str(fleet.path)], len(fleet.vehicles)
    kids.start("router", "router", ["-m", "gcs", "router", *f])
    kids.start("sitl", "sitl", ["-m", "sitl.cli", *f])
    per = bridges_per_process("auto", n)
    for a in range(1, n + 1, per):
        ids = f"{a}-{min(n, a + per - 1)}"
        kids.start("agent-bridge", f"bridges-{ids}", ["-m", "agent_bridge", *f, "--ids", ids], BRIDGE_NICE)
    return psutil.Process(kids.start("gcs", "gcs", ["-m", "gcs", "run", *f, "--record", str(record)]).pid)


def run(args: argparse.Namespace, work: Path) -> dict:
    launcher = mavproxy_launcher(args.mavproxy, args.mavproxy_venv)
    fleet = load(fleet_copy(args.fleet, work / "fleet.toml"))
    n = len(fleet.vehicles)
    masters = min(args.masters or n, n)
    kids, mavproxy, session = Supervisor(work), None, None
    try:
        gcs = start_fleet(kids, fleet, work / "gcs.mcap")
        cmd = [str(launcher), "--non-interactive", f"--streamrate={args.streamrate}"]
        cmd += ["--state-basedir", str(work / "mavproxy")]
        cmd += [f"--master=udpout:{v.host}:{v.port}" for v in fleet.vehicles[:masters]]
        (work / "mavproxy").mkdir()
        with (work / "mavproxy.log").open("wb") as log:
            mavproxy = subprocess.Popen(
                cmd, cwd=work / "mavproxy", stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True,
            )  # fmt: skip
        progress(f"{n} vehicles, MAVProxy with {masters} masters; logs in {work}")
        session = open_client(fleet.zenoh.router, None, 60.0)

        def status() -> dict:
            gone = kids.dead() + (["mavproxy"] if mavproxy.poll() is not None else [])
            if gone:
                raise SystemExit(f"bench_mavproxy: {gone[0]} exited; see {work / gone[0]}.log")
            got = [r.ok for r in session.get(keys.gcs_status(fleet.name), timeout=3.0) if r.ok is not None]
            return json.loads(got[0].payload.to_bytes()) if got else {}

        deadline, s = time.monotonic() + args.bringup_timeout_s, {}
        while not (s.get("stage") == "flying" and s.get("phase") == "coverage"):
            if time.monotonic() > deadline:
                raise SystemExit(f"bench_mavproxy: not flying after {args.bringup_timeout_s:g} s: {s}")
            time.sleep(1.0)
            s = status()
        progress(f"the fleet flies; {args.settle_s:g} s to settle, then a window of {args.window_s:g} s")
        time.sleep(args.settle_s)
        mp = psutil.Process(mavproxy.pid)
        s0, t0, busy0 = status(), time.time(), busy_s()
        (g0, _, _), (m0, _, _) = tree_usage(gcs), tree_usage(mp)
        ours0, kinds0 = kids.cpu_seconds() + m0, kids.resources()  # the fleet, both tools, this script
        peak_g = peak_m = procs_m = 0
        while time.time() < t0 + args.window_s:
            time.sleep(min(1.0, max(0.0, t0 + args.window_s - time.time())))
            (g1, rss_g, _), (m1, rss_m, procs_m) = tree_usage(gcs), tree_usage(mp)
            peak_g, peak_m = max(peak_g, rss_g), max(peak_m, rss_m)
        t1, busy1, ours1, kinds1 = time.time(), busy_s(), kids.cpu_seconds() + m1, kids.resources()
        s1 = status()
        progress("window done; stopping every process by its PID")
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not leave children running
        if session is not None:
            session.close()
        if mavproxy is not None:
            stop_process(mavproxy)
        kids.stop(timeout_s=15.0)
    wall = t1 - t0
    mav = tlog_counts(work / "mavproxy" / "mav.tlog", t0, t1)
    rec0, rec1, agents = s0.get("recorder") or {}, s1.get("recorder") or {}, s1.get("agents", [])
    return {
        "format": "covernet.bench_mavproxy/1",
        "fleet": fleet.name,
        "mode": "concurrent: both connected to the same sitl vehicles, measured over the same window",
        "window_s": round(wall, 2),
        "sitl_pace": round((s1.get("sim_time_s", 0.0) - s0.get("sim_time_s", 0.0)) / wall, 3),
        "coverage_s": [s0.get("coverage_time_s"), s1.get("coverage_time_s")],
        "converged_s": s1.get("converged_s"),
        "machine_busy_cores": round((busy1 - busy0) / wall, 2),
        "others_cores": round(max(0.0, busy1 - busy0 - (ours1 - ours0)) / wall, 2),
        "cores_by_kind": {k: round((e["cpu_s"] - kinds0[k]["cpu_s"]) / wall, 3) for k, e in kinds1.items()},
        "machine_cores": psutil.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "gcs": figures(n, g1 - g0, wall, peak_g)
        | {
            "links_ok": sum(a["link"] == "ok" for a in agents),
            "links_heard": sum(a["link_rate_hz"] > 0 for a in agents),
            "mavlink_msgs_per_s": round(sum(a["link_rate_hz"] for a in agents), 1),
            "mcap_mb": round(rec1.get("bytes", 0) / 2**20, 2),
            "mcap_mb_in_window": round((rec1.get("bytes", 0) - rec0.get("bytes", 0)) / 2**20, 2),
            "mcap_messages_in_window": rec1.get("messages", 0) - rec0.get("messages", 0),
        },
        "mavproxy": figures(masters, m1 - m0, wall, peak_m)
        | {"version": versions(launcher), "streamrate": args.streamrate, "processes": procs_m, **mav}
        | {"received_per_s": round(mav["received"] / wall, 1)},
    }


def figures(vehicles: int, cpu_s: float, wall_s: float, peak_rss_b: int) -> dict:
    """One tool over the window: cores, ms of CPU per vehicle-second, peak RSS."""
    return {
        "vehicles": vehicles,
        "cpu_s": round(cpu_s, 3),
        "cores": round(cpu_s / wall_s, 4),
        "cpu_ms_per_vehicle_s": round(1e3 * cpu_s / wall_s / vehicles, 3),
        "peak_rss_mb": round(peak_rss_b / 2**20, 1),
    }


def report(doc: dict) -> list[str]:
    """The markdown table and what each tool did; sets ``doc["ratio_gcs_over_mavproxy"]``."""
    g, m = doc["gcs"], doc["mavproxy"]
    ratio = doc["ratio_gcs_over_mavproxy"] = round(g["cpu_ms_per_vehicle_s"] / m["cpu_ms_per_vehicle_s"], 3)
    lines = [
        "| tool | vehicles | CPU (cores, mean) | CPU per vehicle (ms per vehicle-s) | peak RSS (MB) | gcs / MAVProxy |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, e, r in (("gcs (`gcs run --record`)", g, f"{ratio:.2f}x"), (m["version"], m, "1")):
        lines.append(
            f"| {name} | {e['vehicles']} | {e['cores']:.3f} | {e['cpu_ms_per_vehicle_s']:.2f} | "
            f"{e['peak_rss_mb']:.0f} | {r} |"
        )
    return [
        *lines,
        "",
        f"goal: the gcs at <= {GOAL_RATIO}x MAVProxy's CPU per vehicle: "
        f"{'PASS' if ratio <= GOAL_RATIO else 'MISS'} ({ratio:.2f}x)",
        f"{doc['mode']}: {doc['window_s']:.1f} s while the fleet covered (coverage {doc['coverage_s'][0]} "
        f"-> {doc['coverage_s'][1]} simulated s, converged to 0.5 m at {doc['converged_s']} s, the sitl at "
        f"{doc['sitl_pace']:.2f}x real time); machine {doc['machine_busy_cores']:.2f} of "
        f"{doc['machine_cores']} cores busy ({doc['others_cores']:.2f} outside the fleet's processes and "
        f"the tools: other users, the kernel), load {doc['load_average']}",
        f"* gcs: supervises {g['vehicles']} links and their bridges ({g['links_heard']} links heard and "
        f"{g['mavlink_msgs_per_s']:.0f} MAVLink msgs/s in the last 2 s, {g['links_ok']} up by its "
        f"heartbeat timeout); records an MCAP of {g['mcap_mb']:.1f} MB "
        f"(+{g['mcap_mb_in_window']:.1f} MB, {g['mcap_messages_in_window']:,} messages in the window)",
        f"* MAVProxy (--streamrate {m['streamrate']}): {m['vehicles']} links, {m['systems_heard']} "
        f"vehicles heard in the window, {m['received']:,} messages received ({m['received_per_s']:.0f}/s), "
        f"{m['sent']:,} sent; tlog {m['tlog_mb']:.1f} MB; {m['processes']} process(es)",
    ]


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add = ap.add_argument
    add("--fleet", type=Path, default=REPO / "deploy" / "fleet.toml", help="default: deploy/fleet.toml")
    add("--mavproxy", help="MAVProxy's launcher (default: $COVERNET_MAVPROXY, else --mavproxy-venv's)")
    add("--mavproxy-venv", type=Path, default=DEFAULT_VENV, help="made as .ci/run makes it if absent")
    add("--masters", type=int, default=0, help="MAVProxy links: the first N vehicles (default: all)")
    add("--streamrate", type=int, default=-1, help="MAVProxy's (default -1: leave the fleet's rates)")
    add("--window-s", type=float, default=30.0, help="the measured window (default 30 s)")
    add("--settle-s", type=float, default=5.0, help="wait this long once the fleet flies (default 5 s)")
    add("--bringup-timeout-s", type=float, default=240.0, help="give up if not flying by then (240 s)")
    add("--json", type=Path, help="write the figures here")
    add("--keep", action="store_true", help="keep the work folder (logs, MCAP, tlog)")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, _interrupt)
    work = Path(tempfile.mkdtemp(prefix="bench-mavproxy-"))
    started, done = time.monotonic(), False
    try:
        doc = run(args, work)
        done = True
    except KeyboardInterrupt:
        print("bench_mavproxy: interrupted; every process stopped", file=sys.stderr)
        return 130
    finally:
        if done and not args.keep:
            shutil.rmtree(work, ignore_errors=True)
        elif not done:
            print(f"bench_mavproxy: logs kept in {work}", file=sys.stderr)
    doc["wall_s"] = round(time.monotonic() - started, 1)
    print("\n".join(report(doc)) + f"\n(run wall time {doc['wall_s']:.0f} s)")
    if args.json:
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
