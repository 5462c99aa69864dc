"""Command line of ``agent-bridge``: one vehicle's companion computer (or several, hosted
together on a small machine).

Exit codes: 0 stopped cleanly, 1 failure (no Zenoh router, the vehicle link cannot open),
2 bad input.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path

import numpy as np

from agent_bridge.bridge import Bridge
from agent_bridge.host import BridgeHost
from fleet import processreports
from fleet.atomicfile import write_atomic
from fleet.errors import FleetError
from fleet.ids import parse_ids
from fleet.mavconn import MavlinkUrlError, parse_url
from fleet.processreports import BridgeReport, BridgeReportFile
from fleet.signing import read_key_file
from fleet.zsession import ZenohUnavailableError, open_client

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


def _pct(values: np.ndarray, q: float) -> str:
    return f"{np.percentile(values, q):.2f}" if len(values) else "-"


def bridge_summary(b: Bridge) -> BridgeReport:
    """One bridge's counts and latency percentiles, for --stats-json and the exit log."""
    st = b.policy.stats
    lat = np.asarray(st.latency_ms)
    # due: every tick of the time in coverage at the tick's rate (a starved tick is a miss)
    span = (st.last_due_wall - st.first_due_wall) if st.first_due_wall is not None else 0.0
    due = round(st.ticks_due) + 1 if st.first_due_wall is not None else 0
    return BridgeReport(
        id=b.agent_id,
        setpoints=st.setpoints,
        due=max(due, st.due),
        active_wall_s=round(span, 3),
        decisions=st.decisions,
        queries=st.queries,
        stale_events=st.stale_events,
        separation_acts=b.policy.separation_acts,
        nearby_stale=b.policy.nearby_stale,
        mavlink_rejected=b.link.link.stats.rejected,
        latency_ms_p50=float(np.percentile(lat, 50)) if len(lat) else None,
        latency_ms_p99=float(np.percentile(lat, 99)) if len(lat) else None,
        latency_ms=[round(float(x), 3) for x in lat[-2000:]],
        reaction_ms=[round(float(x), 3) for x in st.reaction_ms[-2000:]],
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="agent-bridge",
        description=(
            "The companion computer of one vehicle: takes the mission from the gcs over Zenoh, reads its vehicle's "
            "position over MAVLink, exchanges states with its in-neighbours, asks its sensor for the targets in its zone, "
            "learns its weights and streams SET_POSITION_TARGET_LOCAL_NED. Either --id and --mavlink (one bridge, as on a "
            "real companion computer), or --fleet and --ids (several bridges in one process, each with its own link)."
        ),
    )
    parser.add_argument("--id", type=int, help="this agent's id (paper numbering)")
    parser.add_argument(
        "--mavlink",
        help="the vehicle link, a pymavlink URL: udpout:127.0.0.1:5760, udpin:0.0.0.0:14550, /dev/ttyACM0,115200",
    )
    parser.add_argument(
        "--zenoh",
        type=Path,
        default=None,
        help="Zenoh client config (JSON5); default: a client of tcp/127.0.0.1:7447",
    )
    parser.add_argument(
        "--router",
        default=None,
        help="the Zenoh router endpoint, if no --zenoh config (default tcp/127.0.0.1:7447)",
    )
    parser.add_argument(
        "--fleet-name",
        default=None,
        help="follow only this fleet's mission (default: the first that names this agent)",
    )
    parser.add_argument(
        "--fleet", type=Path, default=None, help="fleet file, with --ids: vehicle links and router from it"
    )
    parser.add_argument(
        "--ids", type=parse_ids, default=None, help="agents to host in this process, e.g. 6-57"
    )
    parser.add_argument(
        "--zenoh-timeout-s", type=float, default=60.0, help="how long to wait for the router (default 60 s)"
    )
    parser.add_argument(
        "--signing-key-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="sign the MAVLink link with this key (64 hex digits; with --fleet, the fleet file's "
        "[vehicles] signing_key_file is the default)",
    )
    parser.add_argument(
        "--stats-json", type=Path, default=None, help="on exit, write each bridge's counts and latencies here"
    )
    parser.add_argument(
        "--weight-solver",
        choices=("closed", "osqp"),
        default="closed",
        help="the weight QP: closed (default), its exact solution by active sets; osqp, OSQP "
        "warm-started and checked against the closed form to 1e-6 (loads scipy: about 0.6 s and "
        "40 MB more per process)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s agent-bridge: %(message)s",
        stream=sys.stderr,
    )
    sys.setswitchinterval(0.0005)
    log = logging.getLogger("agent_bridge")
    router = args.router or DEFAULT_ROUTER
    fleet_name = args.fleet_name
    try:
        if args.ids is not None:
            if args.fleet is None:
                parser.error("--ids needs --fleet (the vehicles' links come from the fleet file)")
            from fleet.fleetfile import load

            fleet = load(args.fleet, spawns=False)  # the links only: no spawn grid, no scipy
            fleet_name = fleet_name or fleet.name
            router = args.router or fleet.zenoh.router
            bad = [i for i in args.ids if not 1 <= i <= fleet.network.n_agents]
            if bad:
                print(
                    f"agent-bridge: error: --ids: agent {bad[0]} is not in {fleet.path} (1..{fleet.network.n_agents})",
                    file=sys.stderr,
                )
                return 2
            specs = [
                (i, f"udpout:{fleet.vehicle(i).host}:{fleet.vehicle(i).port}", fleet.vehicle(i).system_id)
                for i in args.ids
            ]
            config = args.zenoh or fleet.zenoh.config
            key = fleet.signing_key
        else:
            if args.id is None or args.mavlink is None:
                parser.error("give --id and --mavlink (or --fleet and --ids)")
            if args.id < 1:
                parser.error("--id must be >= 1")
            parse_url(args.mavlink)
            specs = [(args.id, args.mavlink, None)]
            config = args.zenoh
            key = None
        if config is not None and not Path(config).is_file():
            print(f"agent-bridge: error: --zenoh: {config} is not a readable file", file=sys.stderr)
            return 2
        if args.signing_key_file is not None:
            key = read_key_file(args.signing_key_file)
        bridges = [Bridge(agent_id, url, sysid, key, args.weight_solver) for agent_id, url, sysid in specs]
    except MavlinkUrlError as exc:
        print(f"agent-bridge: error: --mavlink: {exc}", file=sys.stderr)
        return 2
    except FleetError as exc:
        print(f"agent-bridge: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"agent-bridge: error: cannot open the vehicle link: {exc}", file=sys.stderr)
        return 1
    stopping = {"flag": False}

    def stop(signum, _frame) -> None:
        stopping["flag"] = True
        if host is not None:
            host.stop_event.set()

    host = None
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        session = open_client(
            router, config, args.zenoh_timeout_s, lambda: stopping["flag"], shared_memory=False
        )
    except ZenohUnavailableError as exc:
        print(f"agent-bridge: error: {exc}", file=sys.stderr)
        for b in bridges:
            b.close()
        return 1
    host = BridgeHost(session, bridges, fleet_name)
    if stopping["flag"]:
        host.stop_event.set()
    ids = [b.agent_id for b in bridges]
    log.info(
        "bridging agent%s %s",
        "s" if len(ids) > 1 else "",
        ids[0] if len(ids) == 1 else f"{ids[0]}..{ids[-1]} ({len(ids)})",
    )
    try:
        host.run()
    finally:
        host.close()
        session.close()
        summary = [bridge_summary(b) for b in bridges]
        sent, due = sum(x.setpoints for x in summary), sum(x.due for x in summary)
        lat = (
            np.concatenate([np.asarray(b.policy.stats.latency_ms) for b in bridges])
            if bridges
            else np.zeros(0)
        )
        log.info(
            "stopped: %d setpoints of %d due (%d missed), latency p50 %s ms p99 %s ms, %d decisions, %d sensor queries, "
            "%d stale-neighbour holds, %d payloads rejected",
            sent,
            due,
            max(0, due - sent),
            _pct(lat, 50),
            _pct(lat, 99),
            sum(x.decisions for x in summary),
            sum(x.queries for x in summary),
            sum(x.stale_events for x in summary),
            host.rejected,
        )
        if args.stats_json is not None:
            stats = BridgeReportFile(
                bridges=summary, rejected_payloads=host.rejected, late_ticks=host.late_ticks
            )
            write_atomic(args.stats_json, processreports.encode(stats))
    return 0


if __name__ == "__main__":
    sys.exit(main())
