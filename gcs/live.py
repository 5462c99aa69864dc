"""``gcs router``, ``gcs run``, ``gcs up``, ``gcs status`` and ``gcs cmd``: the live fleet."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from covernet.targets import write_csv
from fleet import keys, zsession
from fleet.codecs import TIME_SCALE_RANGE
from fleet.fleetfile import Fleet, load
from fleet.states import BridgeStatus
from fleet.zsession import ZenohUnavailableError, open_client, router_config
from gcs import credentials, report
from gcs.braking import braking_warnings
from gcs.daemon import GroundStation
from gcs.recorder import FlightRecorder
from gcs.supervisor import Supervisor, own_resources

log = logging.getLogger(__name__)

#: ``--bridges-per-process auto``: at most this many bridge processes per core.
PROCESSES_PER_CORE = 8
#: Scheduling niceness of the bridge processes gcs up starts (the sitl and the gcs keep 0).
BRIDGE_NICE = 5


# -------------------------------------------------------------------------------- router


def cmd_router(args: argparse.Namespace) -> int:
    fleet = load(args.fleet)
    config = args.config
    listen = args.listen or fleet.zenoh.router
    conf = router_config([listen], config)
    if config is not None:
        if args.listen is not None:
            conf.insert_json5("listen/endpoints", json.dumps([args.listen]))
        listen = ", ".join(json.loads(conf.get_json("listen/endpoints")) or ["(nothing)"])
    if args.connect:
        conf.insert_json5("connect/endpoints", json.dumps(args.connect))
    stop = threading.Event()
    _on_signals(stop.set)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        print(f"gcs router: error: cannot listen on {listen}: {exc}", file=sys.stderr)
        return 1
    log.info(
        "Zenoh router for fleet %s listening on %s%s%s",
        fleet.name,
        listen,
        f", joining {', '.join(args.connect)}" if args.connect else "",
        f" (config {config})" if config else "",
    )
    try:
        while not stop.wait(1.0):
            pass
    finally:
        session.close()
    return 0


# ----------------------------------------------------------------------------------- run


def _on_signals(handler) -> None:
    def on_signal(signum, _frame) -> None:
        log.info("%s", signal.Signals(signum).name)
        handler()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)


def _print_status(gs: GroundStation) -> None:
    s = gs.status()
    rows = s["agents"]
    active = sum(1 for r in rows if r["bridge"] == BridgeStatus.ACTIVE)
    errs = [r["to_plan_m"] for r in rows if r["to_plan_m"] is not None]
    print(
        f"[{s['sim_time_s']:8.1f} s] stage {s['stage']:<9} phase {s['phase']:<8} "
        f"links {sum(r['link'] == 'ok' for r in rows)}/{len(rows)} bridges active {active}/{len(rows)} "
        f"worst to plan {max(errs) if errs else float('nan'):7.2f} m"
        + (f"  converged at {s['converged_s']:.2f} s" if s["converged_s"] is not None else ""),
        file=sys.stderr,
        flush=True,
    )


def cmd_run(args: argparse.Namespace) -> int:
    fleet = load(args.fleet)
    targets = fleet.targets(args.targets)
    stop = threading.Event()
    _on_signals(stop.set)
    try:
        session = open_client(
            fleet.zenoh.router, args.zenoh or fleet.zenoh.config, args.zenoh_timeout_s, stop.is_set
        )
    except ZenohUnavailableError as exc:
        print(f"gcs run: error: {exc}", file=sys.stderr)
        return 1
    rec = _recorder(args.record, fleet)
    gs = GroundStation(fleet, session, targets, args.time_scale, bring_up=not args.no_bring_up, recorder=rec)
    last_print = 0.0
    try:
        while not stop.is_set():
            gs.step()
            if time.time() - last_print > 5.0:
                last_print = time.time()
                _print_status(gs)
            if gs.stage_failed:
                print(f"gcs run: {gs.stage_failed}; landing the fleet", file=sys.stderr)
                break
        return _land_and_close(gs, session, 0 if gs.stage_failed is None else 1)
    except KeyboardInterrupt:
        return _land_and_close(gs, session, 130)
    except Exception as exc:  # a bug: say so, and leave the fleet to the mission's policy
        log.exception("gcs run: unexpected error")
        policy = fleet.mission.on_gcs_loss
        print(
            f"gcs run: error: {type(exc).__name__}: {exc}; the gcs leaves, and the bridges apply the "
            f"mission's on_gcs_loss = {policy!r}",
            file=sys.stderr,
        )
        for close in (gs.close, session.close):  # the liveliness token goes with the session
            try:
                close()
            except Exception:
                log.exception("gcs run: while closing")
        return 1
    finally:
        _close_recorder(rec)


def _recorder(path: Path | None, fleet: Fleet) -> FlightRecorder | None:
    if path is None:
        return None
    rec = FlightRecorder(path, fleet, source="live")
    print(f"gcs: recording the flight to {path}", file=sys.stderr)
    return rec


def _close_recorder(rec: FlightRecorder | None) -> None:
    if rec is not None:
        rec.close()
        st = rec.stats()
        print(
            f"gcs: flight log {rec.path}: {st['messages']} messages, {st['bytes'] / 1e6:.1f} MB"
            + (f", {st['dropped']} not recorded" if st.get("dropped") else ""),
            file=sys.stderr,
        )


def _land_and_close(gs: GroundStation, session: zenoh.Session, code: int, timeout_s: float = 90.0) -> int:
    """Land every vehicle (Ctrl-C, SIGTERM, a failed stage) and wait for them to disarm."""
    gs.land_all("gcs stopping")
    deadline = time.time() + timeout_s
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    while time.time() < deadline:
        gs.step()
        airborne = [v.agent_id for v in gs.vehicles.views if v.armed and v.alive(time.time())]
        if not airborne:
            break
        if int(time.time()) % 5 == 0:
            time.sleep(0.01)
    airborne = [v.agent_id for v in gs.vehicles.views if v.armed and v.alive(time.time())]
    if airborne:
        print(
            f"gcs: {len(airborne)} vehicle(s) still armed after {timeout_s:.0f} s: {airborne[:10]}",
            file=sys.stderr,
        )
    gs.close()
    session.close()
    return code


# ------------------------------------------------------------------------------- status, cmd


def _client(args: argparse.Namespace) -> tuple[Fleet, zenoh.Session]:
    """The operator tools' session: ``--zenoh``, the fleet file's config, or the login a running
    ``gcs up`` of this fleet left for its operator."""
    fleet = load(args.fleet)
    config = args.zenoh or fleet.zenoh.config or credentials.operator_config(fleet)
    return fleet, open_client(fleet.zenoh.router, config, args.zenoh_timeout_s)


def cmd_status(args: argparse.Namespace) -> int:
    fleet, session = _client(args)
    try:
        while True:
            replies = [r for r in session.get(keys.gcs_status(fleet.name), timeout=3.0) if r.ok is not None]
            if not replies:
                print(f"gcs status: no gcs of fleet {fleet.name} answered", file=sys.stderr)
                return 1
            status = json.loads(replies[0].ok.payload.to_bytes())
            if args.json:
                print(json.dumps(status, indent=1))
            else:
                print(_status_table(status))
            if not args.watch:
                return 0
            time.sleep(args.watch)
            print("\033[2J\033[H", end="")
    except KeyboardInterrupt:
        return 0
    finally:
        session.close()


def _status_table(s: dict) -> str:
    lines = [
        f"fleet {s['fleet']}  mission v{s['mission_version']}  phase {s['phase']}  stage {s['stage']}  "
        f"t {s['sim_time_s']:.1f} s  coverage {s['coverage_time_s']} s  converged {s['converged_s']}  "
        f"rejected payloads {s['rejected_payloads']}",
        f"{'id':>4} {'role':<8} {'link':<5} {'Hz':>5} {'mode':>9} {'arm':<3} {'bridge':<10} {'to sp m':>8} {'to plan m':>9} {'zone':<14} {'batt':>4}",
    ]
    for r in s["agents"]:
        lines.append(
            f"{r['id']:>4} {r['role']:<8} {r['link']:<5} {r['link_rate_hz']:>5.1f} {r['mode']:>9} {'yes' if r['armed'] else 'no':<3} "
            f"{r['bridge']:<10} {_num(r['to_setpoint_m']):>8} {_num(r['to_plan_m']):>9} {r['zone']!s:<14} {r['battery_pct']:>4}"
        )
    for e in s["events"][-8:]:
        lines.append(f"  [{e['t_s']:8.2f} s] {e['kind']}: {e['text']}")
    return "\n".join(lines)


def _num(value) -> str:
    return "-" if value is None else f"{value:.3f}"


def cmd_cmd(args: argparse.Namespace) -> int:
    payload = b""
    if args.verb == "update":
        if args.mission is None:
            print("gcs cmd update: error: give the new fleet file with --mission FILE", file=sys.stderr)
            return 2
        load(args.mission)  # a bad file is a one-line error here, before the gcs sees it
        payload = args.mission.read_bytes()
    fleet, session = _client(args)
    try:
        replies = [r for r in session.get(keys.command(fleet.name, args.verb), payload=payload, timeout=6.0)]
        ok = [r for r in replies if r.ok is not None]
        if not ok:
            print(f"gcs cmd: no gcs of fleet {fleet.name} answered", file=sys.stderr)
            return 1
        answer = json.loads(ok[0].ok.payload.to_bytes())
        if not answer.get("ok"):
            print(f"gcs cmd {args.verb}: refused: {answer.get('error')}", file=sys.stderr)
            return 1
        print(f"gcs cmd {args.verb}: done, fleet phase {answer.get('phase')}")
        return 0
    finally:
        session.close()


# ------------------------------------------------------------------------------------ up


def cmd_up(args: argparse.Namespace) -> int:
    fleet = load(args.fleet)
    targets = fleet.targets(args.targets)
    until = args.until
    stop = threading.Event()
    _on_signals(stop.set)
    work = Path(tempfile.mkdtemp(prefix="covernet-up-"))
    children = Supervisor(work)
    n = fleet.network.n_agents
    started = time.time()
    print(
        f"gcs up: {fleet.name}: {n} agents, {len(targets)} targets ({targets.name}); logs in {work}",
        file=sys.stderr,
    )
    busy = _busy_ports(fleet)
    if busy:
        print(f"gcs up: error: {busy} (is another fleet running?)", file=sys.stderr)
        return 1
    fleet_arg = ["--fleet", str(fleet.path)]
    code = 1
    session = None
    gs = None
    rec = None
    per = bridges_per_process(args.bridges_per_process, n)
    ids = [v.agent_id for v in fleet.vehicles]
    groups = {_bridge_name(g): tuple(g) for g in (ids[k : k + per] for k in range(0, n, per))}
    creds = None if fleet.zenoh.config is not None else credentials.make(fleet, groups, work / "zenoh")
    operator = None
    try:
        if creds is None:  # the fleet file's own deployment (TLS and its ACL)
            children.start("router", "router", ["-m", "gcs", "router", *fleet_arg])
        else:
            children.start(
                "router", "router", ["-m", "gcs", "router", *fleet_arg, "--config", str(creds.router_config)]
            )
            operator = credentials.publish_operator(creds, fleet.name)
            print(f"gcs up: operator tools (gcs status, gcs cmd) log in with {operator}", file=sys.stderr)

        def login(name: str) -> list[str]:
            return [] if creds is None else ["--zenoh", str(creds.clients[name])]

        sitl_args = [
            "-m",
            "sitl.cli",
            *fleet_arg,
            "--speedup",
            str(args.speedup),
            "--stats-json",
            str(work / "sitl.json"),
        ]
        if args.targets is not None:
            csv = work / "targets.csv"
            write_csv(targets, csv)
            sitl_args += ["--targets", str(csv)]
        children.start("sitl", "sitl", [*sitl_args, *login("sitl")])
        for name, group in groups.items():
            if len(group) == 1:
                v = fleet.vehicle(group[0])
                where = [
                    "--id",
                    str(v.agent_id),
                    "--mavlink",
                    f"udpout:{v.host}:{v.port}",
                    "--router",
                    fleet.zenoh.router,
                ]
            else:
                where = ["--fleet", str(fleet.path), "--ids", f"{group[0]}-{group[-1]}"]
            if fleet.signing_key_path is not None:
                where += ["--signing-key-file", str(fleet.signing_key_path)]
            children.start(
                "agent-bridge",
                name,
                [
                    "-m",
                    "agent_bridge",
                    *where,
                    "--fleet-name",
                    fleet.name,
                    "--stats-json",
                    str(work / f"{name}.json"),
                    *login(name),
                ],
                # the sitl stands for the vehicles' own flight controllers, which never wait for
                # a companion computer's CPU: on a shared machine the bridges yield to it
                nice=BRIDGE_NICE,
            )
        gcs_config = fleet.zenoh.config if creds is None else creds.clients["gcs"]
        session = open_client(fleet.zenoh.router, gcs_config, 60.0, stop.is_set)
        rec = _recorder(args.record, fleet)
        gs = GroundStation(fleet, session, targets, args.speedup, recorder=rec)
        last_print = 0.0
        done_reason = ""
        window: list[tuple[float, float]] = []  # (wall, cpu) from 5 s into coverage
        while not stop.is_set():
            gs.step()
            now = time.time()
            cov_t = gs.coverage_time_s()
            if cov_t is not None and cov_t >= 5.0 and (not window or now - window[-1][0] >= 1.0):
                window.append((now, children.cpu_seconds()))
            if now - last_print > 2.0:
                last_print = now
                _print_status(gs)
                dead = children.dead()
                if dead:
                    done_reason = f"process(es) died: {', '.join(dead[:5])}"
                    break
            if gs.stage_failed:
                done_reason = gs.stage_failed
                break
            cov = cov_t
            if until == "converged" and gs.converged_sim_s is not None:
                done_reason = f"converged at {gs.converged_sim_s:.2f} s"
                code = 0
                break
            if until != "converged" and cov is not None and cov >= float(until):
                done_reason = f"{float(until):.0f} s of coverage flown"
                code = 0
                break
            if until == "converged" and cov is not None and cov > args.max_coverage_s:
                done_reason = f"not converged after {args.max_coverage_s:.0f} s of coverage"
                break
        else:
            done_reason = "interrupted"
            code = 130
        print(f"gcs up: {done_reason}", file=sys.stderr)
        wall_s = time.time() - started
        children.stop()  # their exact usage comes with their exit
        resources = children.resources()
        resources["gcs"] = own_resources()
        if len(window) >= 2:
            resources["_coverage_cores"] = round(
                (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0]), 3
            )
        doc = _up_document(gs, resources, wall_s, done_reason, _stats_files(work, n))
        if rec is not None:
            rec.flush()
            doc["recorder"] = {"path": str(rec.path), **rec.stats()}
        _print_summary(doc)
        if args.json:
            report.write_json(doc, args.json)
            print(f"gcs up: summary written to {args.json}", file=sys.stderr)
        return code
    except ZenohUnavailableError as exc:
        print(f"gcs up: error: {exc} (see {work}/router.log)", file=sys.stderr)
        return 1
    finally:
        if gs is not None:
            gs.close()
        if session is not None:
            session.close()
        children.stop()
        _close_recorder(rec)
        credentials.withdraw_operator(fleet.name, operator)


def _bridge_name(group: list[int]) -> str:
    """A bridge process's name (its log, its stats file, its Zenoh login)."""
    return f"bridge-{group[0]}" if len(group) == 1 else f"bridges-{group[0]}-{group[-1]}"


def _busy_ports(fleet: Fleet) -> str:
    """A vehicle port or the router port another process already holds, described; else ''."""
    import socket

    for v in fleet.vehicles:
        with socket.socket(socket.AF_INET6 if ":" in v.host else socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind((v.host, v.port))
            except OSError:
                return f"UDP port {v.host}:{v.port} of vehicle {v.agent_id} is in use"
    endpoint = fleet.zenoh.router
    if endpoint.startswith("tcp/"):
        host, _, port = endpoint[4:].rpartition(":")
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a closed router's TIME_WAIT is no owner
            try:
                s.bind((host.strip("[]"), int(port)))
            except OSError:
                return f"the router endpoint {endpoint} is in use"
    return ""


def bridges_per_process(setting: str, n_agents: int) -> int:
    """Agents per bridge process: a number, or ``auto`` (one per agent while the machine has a
    core for every AGENTS_PER_CORE agents, else as few processes as keep within that)."""
    if setting != "auto":
        return max(1, int(setting))
    cores = os.cpu_count() or 1
    processes = max(1, min(n_agents, cores * PROCESSES_PER_CORE))
    return -(-n_agents // processes)


def _stats_files(work: Path, n: int) -> dict:
    """What the sitl and the bridges reported on exit: setpoint rates, misses, latency."""
    out: dict = {}
    sitl = work / "sitl.json"
    if sitl.is_file():
        out["sitl"] = json.loads(sitl.read_text())
    bridges = []
    for path in sorted(work.glob("bridge*.json")):
        bridges.extend(json.loads(path.read_text())["bridges"])
    if bridges:
        lat = np.concatenate(
            [np.asarray(b["latency_ms"], dtype=float) for b in bridges if b["latency_ms"]] or [np.zeros(0)]
        )
        react = np.concatenate(
            [np.asarray(b.get("reaction_ms", []), dtype=float) for b in bridges] or [np.zeros(0)]
        )
        rates = [b["setpoints"] / b["active_wall_s"] for b in bridges if b["active_wall_s"] > 0]
        sent, due = sum(b["setpoints"] for b in bridges), sum(b["due"] for b in bridges)
        out["bridges"] = {
            "reported": len(bridges),
            "setpoint_rate_hz_min": round(min(rates), 3) if rates else None,
            "setpoint_rate_hz_median": round(float(np.median(rates)), 3) if rates else None,
            "setpoints": sent,
            "due": due,
            "missed_pct": round(100.0 * max(0, due - sent) / due, 3) if due else None,
            "latency_ms_p50": round(float(np.percentile(lat, 50)), 3) if len(lat) else None,
            "latency_ms_p99": round(float(np.percentile(lat, 99)), 3) if len(lat) else None,
            "reaction_ms_p50": round(float(np.percentile(react, 50)), 3) if len(react) else None,
            "reaction_ms_p99": round(float(np.percentile(react, 99)), 3) if len(react) else None,
            "decisions": sum(b["decisions"] for b in bridges),
            "sensor_queries": sum(b["queries"] for b in bridges),
            "stale_holds": sum(b["stale_events"] for b in bridges),
            "separation_acts": sum(b.get("separation_acts", 0) for b in bridges),
            "nearby_stale": sum(b.get("nearby_stale", 0) for b in bridges),
        }
    return out


def _up_document(gs: GroundStation, resources: dict, wall_s: float, reason: str, stats: dict) -> dict:
    plan = gs.plan
    agents = report.agents_section(plan)
    pos = gs.vehicles.positions()
    for entry in agents:
        p = pos[entry["id"] - 1]
        entry["final_position"] = None if np.isnan(p).any() else [round(float(c), 6) for c in p]
    coverage_cores = resources.pop("_coverage_cores", None)
    truth = stats.get("sitl", {})
    flight = gs.flight_metrics()
    if flight and truth.get("min_separation_m") is not None:
        # the simulation knows the truth: report it, and what the gcs saw next to it
        start = gs.coverage_start_sim_s or 0.0
        flight["min_separation_observed_m"] = flight["min_separation_m"]
        flight["min_separation_observed"] = flight["min_separation"]
        flight["min_separation_m"] = flight["min_horizontal_separation_m"] = truth["min_separation_m"]
        flight["min_separation"] = {
            "t_s": round(truth["min_separation_t_s"] - start, 3),
            "agents": truth["min_separation_agents"],
            "source": "sitl: horizontal, airborne vehicles at one altitude, every physics step, whole flight",
        }
    total_cpu = round(sum(r["cpu_s"] for r in resources.values()), 2)
    return {
        "format": "covernet.up/1",
        "fleet": gs.fleet.name,
        "fleet_file": str(gs.fleet.path),
        "outcome": reason,
        "mission": report.mission_section(gs.fleet),
        "plan": report.plan_section(plan, gs.targets, 0.0),
        "agents": agents,
        "flight": flight,
        "events": gs.events,
        "processes": stats,
        "resources": {
            "by_kind": resources,
            "total_cpu_s": total_cpu,
            "wall_s": round(wall_s, 2),
            "mean_cores": round(total_cpu / wall_s, 3) if wall_s > 0 else None,
            "coverage_cores": coverage_cores,
        },
    }


def _print_summary(doc: dict) -> None:
    f = doc["flight"]
    r = doc["resources"]
    lines = ["", "summary"]
    if "plan" in doc:
        lines += [f"  {note}" for note in report.plan_notes(doc) if note.startswith("WARNING")]
    if f and f.get("braking"):
        lines += [f"  WARNING: {line}" for line in braking_warnings(f["braking"])]
    if f:
        lines += [
            f"  converged to 0.5 m of the plan at {_num(f.get('converged_0p5_s'))} s, to 0.1 m at {_num(f.get('converged_0p1_s'))} s (from coverage start)",
            f"  worst final error to the plan {_num(f.get('final_max_error_m'))} m; minimum separation {_num(f.get('min_separation_m'))} m "
            f"(agents {f.get('min_separation', {}).get('agents')} at {_num(f.get('min_separation', {}).get('t_s'))} s); "
            f"as the gcs saw it {_num(f.get('min_separation_observed_m'))} m",
        ]
        if (f.get("largest_view_gap_s") or 0.0) > 1.0:
            lines.append(
                f"  the gcs's view of the fleet had a gap of {_num(f['largest_view_gap_s'])} s "
                "(the gcs was starved of CPU or lost the links): its settle times are that uncertain"
            )
    for kind, e in r["by_kind"].items():
        lines.append(
            f"  {kind:<13} {e['processes']:>3} process(es)  CPU {e['cpu_s']:8.1f} s  peak RSS {e['peak_rss_mb_max']:.0f} MB each, {e['peak_rss_mb_total']:.0f} MB in all"
        )
    lines.append(
        f"  total CPU {r['total_cpu_s']} s over {r['wall_s']} s: {r['mean_cores']} cores on average, "
        f"{r['coverage_cores']} cores while covering (all processes, from 5 s into coverage)"
    )
    b = doc.get("processes", {}).get("bridges")
    if b:
        lines.append(
            f"  setpoints: median {b['setpoint_rate_hz_median']} Hz per vehicle (min {b['setpoint_rate_hz_min']}), "
            f"{b['missed_pct']} % missed; neighbour state -> setpoint p50 {b['latency_ms_p50']} ms, p99 {b['latency_ms_p99']} ms "
            f"from publication (p50 {b['reaction_ms_p50']} ms, p99 {b['reaction_ms_p99']} ms from arrival)"
        )
    sitl = doc.get("processes", {}).get("sitl")
    if sitl:
        lines.append(
            f"  sitl: {sitl['real_time_factor']}x real time over the run, {sitl['overruns']} overruns"
        )
    print("\n".join(lines), file=sys.stderr)


def _until(text: str) -> str:
    if text == "converged":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("--until takes 'converged' or a number of seconds") from None
    if value <= 0:
        raise argparse.ArgumentTypeError("--until: seconds must be > 0")
    return str(value)


def _speedup(text: str) -> float:
    low, high = TIME_SCALE_RANGE
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"--speedup takes a factor in [{low:g}, {high:g}] (got {text!r})")
    return value


def _add_record(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="FILE.mcap",
        help="record the flight (MCAP, flushed every second; review it with gcs log)",
    )


def register(sub: argparse._SubParsersAction) -> None:
    fleet_help = "fleet file (TOML); default: the built-in mission deploy/fleet.toml"
    p = sub.add_parser(
        "router",
        help="run the fleet's Zenoh router",
        description="Run a Zenoh router for the fleet (loopback by default, multicast scouting off).",
    )
    p.add_argument("--fleet", type=Path, default=None, help=fleet_help)
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="a Zenoh router config (JSON5), e.g. deploy/zenoh-router.json5",
    )
    p.add_argument(
        "--listen", default=None, help="endpoint to listen on (default: the fleet file's [zenoh] router)"
    )
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="another router to join, e.g. a host's router joining the ground router "
        "(deploy/zenoh-host-router.json5); repeatable",
    )
    p.set_defaults(func=cmd_router)

    r = sub.add_parser(
        "run",
        help="the ground-station daemon",
        description=(
            "Publish the mission, bring the fleet up in stages (links and bridges, GUIDED, arm, takeoff, coverage), "
            "supervise it, and land it on Ctrl-C or SIGTERM. Commands: gcs cmd hold|resume|land|rtl."
        ),
    )
    r.add_argument("--fleet", type=Path, default=None, help=fleet_help)
    r.add_argument(
        "--targets", type=Path, default=None, help="CSV that replaces the world's targets (for the plan)"
    )
    r.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="the sitl's --speedup (simulated seconds per wall second)",
    )
    r.add_argument(
        "--no-bring-up",
        action="store_true",
        help="pick up a fleet that is already flying (no GUIDED/arm/takeoff)",
    )
    _add_record(r)
    zsession.add_config_argument(r)
    r.add_argument("--zenoh-timeout-s", type=float, default=30.0, help="how long to wait for the router")
    r.set_defaults(func=cmd_run)

    u = sub.add_parser(
        "up",
        help="start everything and fly the mission",
        description=(
            "Start the Zenoh router, the sitl, one agent-bridge process per agent and the gcs; show progress while the fleet "
            "comes up and converges; end with a summary; stop every child on exit, error or Ctrl-C."
        ),
    )
    u.add_argument("--fleet", type=Path, default=None, help=fleet_help)
    u.add_argument("--targets", type=Path, default=None, help="CSV that replaces the world's targets")
    u.add_argument(
        "--until", type=_until, default="converged", help="'converged' (default) or seconds of coverage"
    )
    u.add_argument(
        "--max-coverage-s", type=float, default=60.0, help="give up converging after this much coverage time"
    )
    u.add_argument(
        "--speedup", type=_speedup, default=1.0, help="simulation speed factor (default 1: real time)"
    )
    u.add_argument(
        "--json", type=Path, default=None, help="write the summary (the shape of gcs simulate's file)"
    )
    _add_record(u)
    u.add_argument(
        "--bridges-per-process",
        default="auto",
        metavar="K|auto",
        help="agents per agent-bridge process: 1 is one process per agent, as on real companion computers; "
        f"auto (the default) keeps one per agent while the machine has a core for every {PROCESSES_PER_CORE} "
        "processes and packs them otherwise (on 2 cores, 57 agents run in 15 processes of 4)",
    )
    u.set_defaults(func=cmd_up)

    s = sub.add_parser(
        "status", help="print the live fleet table", description="Ask the running gcs for the fleet table."
    )
    s.add_argument("--fleet", type=Path, default=None, help=fleet_help)
    s.add_argument("--json", action="store_true", help="the raw status document")
    s.add_argument("--watch", type=float, default=0.0, metavar="S", help="refresh every S seconds")
    zsession.add_config_argument(s)
    s.add_argument("--zenoh-timeout-s", type=float, default=10.0)
    s.set_defaults(func=cmd_status)

    c = sub.add_parser(
        "cmd",
        help="operator command to the running gcs",
        description="hold (hold the last setpoints), resume, land, rtl, start, update --mission F (a new mission version).",
    )
    c.add_argument("verb", choices=keys.COMMANDS)
    c.add_argument(
        "--mission", type=Path, default=None, help="with update: the new fleet file (same fleet and vehicles)"
    )
    c.add_argument("--fleet", type=Path, default=None, help=fleet_help)
    zsession.add_config_argument(c)
    c.add_argument("--zenoh-timeout-s", type=float, default=10.0)
    c.set_defaults(func=cmd_cmd)
