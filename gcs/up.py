"""``gcs up``: the whole fleet on this machine — the Zenoh router, the sitl, the agent-bridge
processes and a gcs — flown until it converged (or for a time), then stopped, with a summary.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

from covernet.targets import write_csv
from fleet.codecs import TIME_SCALE_RANGE
from fleet.fleetfile import Fleet, load
from fleet.flightdocuments import RecorderStats
from fleet.zsession import ZenohUnavailableError, open_client
from gcs import credentials, report
from gcs.console import (
    FLEET_HELP,
    add_record_argument,
    close_recorder,
    on_signals,
    open_recorder,
    print_status,
    say,
)
from gcs.daemon import GroundStation
from gcs.liveview import LiveViewError, add_foxglove_arguments, open_live_view
from gcs.supervisor import Supervisor, own_resources
from gcs.upsummary import print_summary, stats_files, up_document

#: ``--bridges-per-process auto``: at most this many bridge processes per core.
PROCESSES_PER_CORE = 8
#: Scheduling niceness of the bridge processes gcs up starts (the sitl and the gcs keep 0).
BRIDGE_NICE = 5


def cmd_up(args: argparse.Namespace) -> int:
    """``gcs up``: start the router, the sitl, the bridges and a gcs; fly until ``--until``;
    stop every child; print (and with ``--json`` write) the summary. Returns the exit code."""
    fleet = load(args.fleet)
    targets = fleet.targets(args.targets)
    until = args.until
    stop = threading.Event()
    on_signals(stop.set)
    work = Path(tempfile.mkdtemp(prefix="covernet-up-"))
    children = Supervisor(work)
    n = fleet.network.n_agents
    started = time.time()
    print(
        f"gcs up: {fleet.name}: {n} agents, {len(targets)} targets ({targets.name}); logs in {work}",
        file=sys.stderr,
    )
    busy = busy_ports(fleet)
    if busy:
        print(f"gcs up: error: {busy} (is another fleet running?)", file=sys.stderr)
        return 1
    try:
        live = open_live_view(args, name=f"covernet fleet {fleet.name}", services=True, prog="gcs up")
    except LiveViewError as exc:
        print(f"gcs up: error: {exc}", file=sys.stderr)
        return 2
    fleet_arg = ["--fleet", str(fleet.path)]
    code = 1
    session = None
    gs = None
    rec = None
    per = bridges_per_process(args.bridges_per_process, n)
    ids = [v.agent_id for v in fleet.vehicles]
    groups = {bridge_name(g): tuple(g) for g in (ids[k : k + per] for k in range(0, n, per))}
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
        rec = open_recorder(args.record, fleet, live)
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
                print_status(gs)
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
        say(f"gcs up: {done_reason}")
        wall_s = time.time() - started
        children.stop()  # their exact usage comes with their exit
        resources = children.resources()
        resources["gcs"] = own_resources()
        if len(window) >= 2:
            resources["_coverage_cores"] = round(
                (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0]), 3
            )
        doc = up_document(gs, resources, wall_s, done_reason, stats_files(work))
        if rec is not None and rec.path is not None:
            rec.flush()
            doc.recorder = RecorderStats(path=str(rec.path), **rec.stats())
        print_summary(doc)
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
        close_recorder(rec)
        if live is not None:
            live.close()
        credentials.withdraw_operator(fleet.name, operator)


def bridge_name(group: list[int]) -> str:
    """A bridge process's name (its log, its stats file, its Zenoh login)."""
    return f"bridge-{group[0]}" if len(group) == 1 else f"bridges-{group[0]}-{group[-1]}"


def busy_ports(fleet: Fleet) -> str:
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


def until_arg(text: str) -> str:
    """``--until``: ``converged`` or a positive number of coverage seconds (as text)."""
    if text == "converged":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("--until takes 'converged' or a number of seconds") from None
    if value <= 0:
        raise argparse.ArgumentTypeError("--until: seconds must be > 0")
    return str(value)


def speedup_arg(text: str) -> float:
    """``--speedup``: a simulation speed factor within the codecs' TIME_SCALE_RANGE."""
    low, high = TIME_SCALE_RANGE
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"--speedup takes a factor in [{low:g}, {high:g}] (got {text!r})")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``up`` subcommand to ``sub``."""
    u = sub.add_parser(
        "up",
        help="start everything and fly the mission",
        description=(
            "Start the Zenoh router, the sitl, one agent-bridge process per agent and the gcs; show progress while the fleet "
            "comes up and converges; end with a summary; stop every child on exit, error or Ctrl-C."
        ),
    )
    u.add_argument("--fleet", type=Path, default=None, help=FLEET_HELP)
    u.add_argument("--targets", type=Path, default=None, help="CSV that replaces the world's targets")
    u.add_argument(
        "--until", type=until_arg, default="converged", help="'converged' (default) or seconds of coverage"
    )
    u.add_argument(
        "--max-coverage-s", type=float, default=60.0, help="give up converging after this much coverage time"
    )
    u.add_argument(
        "--speedup", type=speedup_arg, default=1.0, help="simulation speed factor (default 1: real time)"
    )
    u.add_argument(
        "--json", type=Path, default=None, help="write the summary (the shape of gcs simulate's file)"
    )
    add_record_argument(u)
    add_foxglove_arguments(u)
    u.add_argument(
        "--bridges-per-process",
        default="auto",
        metavar="K|auto",
        help="agents per agent-bridge process: 1 is one process per agent, as on real companion computers; "
        f"auto (the default) keeps one per agent while the machine has a core for every {PROCESSES_PER_CORE} "
        "processes and packs them otherwise (on 2 cores, 57 agents run in 15 processes of 4)",
    )
    u.set_defaults(func=cmd_up)
