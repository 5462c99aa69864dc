"""``gcs router``, ``gcs run``, ``gcs status`` and ``gcs cmd``: the live fleet's router, its
ground-station daemon and the operator's tools (``gcs up`` is :mod:`gcs.up`'s).
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import zenoh

from fleet import keys, zsession
from fleet.fleetfile import Fleet, load
from fleet.zsession import ZenohUnavailableError, open_client, router_config
from gcs import credentials, up
from gcs.console import (
    FLEET_HELP,
    add_record_argument,
    close_recorder,
    compact_status_table,
    on_signals,
    open_recorder,
    print_status,
    say,
    status_table,
)
from gcs.daemon import GroundStation
from gcs.liveview import LiveViewError, add_foxglove_arguments, open_live_view
from gcs.up import BRIDGE_NICE, PROCESSES_PER_CORE, bridges_per_process, cmd_up  # noqa: F401  (re-exported)

log = logging.getLogger(__name__)

# other modules import these from here
_busy_ports = up.busy_ports
_on_signals = on_signals


# -------------------------------------------------------------------------------- router


def cmd_router(args: argparse.Namespace) -> int:
    """``gcs router``: a Zenoh router for the fleet until SIGINT or SIGTERM. Returns the exit code."""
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
    on_signals(stop.set)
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


def cmd_run(args: argparse.Namespace) -> int:
    """``gcs run``: the ground-station daemon until SIGINT, SIGTERM or a failed stage; then it
    lands the fleet. Returns the exit code."""
    fleet = load(args.fleet)
    targets = fleet.targets(args.targets)
    stop = threading.Event()
    on_signals(stop.set)
    try:
        live = open_live_view(args, name=f"covernet fleet {fleet.name}", services=True, prog="gcs run")
    except LiveViewError as exc:
        print(f"gcs run: error: {exc}", file=sys.stderr)
        return 2
    try:
        session = open_client(
            fleet.zenoh.router, args.zenoh or fleet.zenoh.config, args.zenoh_timeout_s, stop.is_set
        )
    except ZenohUnavailableError as exc:
        print(f"gcs run: error: {exc}", file=sys.stderr)
        if live is not None:
            live.close()
        return 1
    rec = open_recorder(args.record, fleet, live)
    gs = GroundStation(fleet, session, targets, args.time_scale, bring_up=not args.no_bring_up, recorder=rec)
    last_print = 0.0
    try:
        while not stop.is_set():
            gs.step()
            if time.time() - last_print > 5.0:
                last_print = time.time()
                print_status(gs)
            if gs.stage_failed:
                say(f"gcs run: {gs.stage_failed}; landing the fleet")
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
        close_recorder(rec)
        if live is not None:
            live.close()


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
    """``gcs status``: the running gcs's fleet table (or ``--json`` document), once or every
    ``--watch`` seconds. Returns the exit code."""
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
            elif args.watch:
                size = shutil.get_terminal_size((100, 24))
                if sys.stdout.isatty():
                    print("\033[2J\033[H", end="")
                print(compact_status_table(status, size.columns, size.lines - 1), flush=True)
            else:
                print(status_table(status))
            if not args.watch:
                return 0
            time.sleep(args.watch)
    except KeyboardInterrupt:
        return 0
    finally:
        session.close()


def cmd_cmd(args: argparse.Namespace) -> int:
    """``gcs cmd VERB``: an operator command to the running gcs. Returns the exit code."""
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


# ------------------------------------------------------------------------------ commands


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``router``, ``run``, ``up``, ``status`` and ``cmd`` to ``sub``, in that order."""
    p = sub.add_parser(
        "router",
        help="run the fleet's Zenoh router",
        description="Run a Zenoh router for the fleet (loopback by default, multicast scouting off).",
    )
    p.add_argument("--fleet", type=Path, default=None, help=FLEET_HELP)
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
    r.add_argument("--fleet", type=Path, default=None, help=FLEET_HELP)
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
    add_record_argument(r)
    add_foxglove_arguments(r)
    zsession.add_config_argument(r)
    r.add_argument("--zenoh-timeout-s", type=float, default=30.0, help="how long to wait for the router")
    r.set_defaults(func=cmd_run)

    up.register(sub)

    s = sub.add_parser(
        "status", help="print the live fleet table", description="Ask the running gcs for the fleet table."
    )
    s.add_argument("--fleet", type=Path, default=None, help=FLEET_HELP)
    s.add_argument("--json", action="store_true", help="the raw status document")
    s.add_argument(
        "--watch",
        type=float,
        default=0.0,
        metavar="S",
        help="refresh every S seconds: a compact table that fits the terminal, the worst agents first",
    )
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
    c.add_argument("--fleet", type=Path, default=None, help=FLEET_HELP)
    zsession.add_config_argument(c)
    c.add_argument("--zenoh-timeout-s", type=float, default=10.0)
    c.set_defaults(func=cmd_cmd)
