"""Command line of ``sitl``: a fleet of MAVLink quadcopters in one process.

Exit codes: 0 stopped cleanly, 1 failure (a port in use, no Zenoh router), 2 bad input.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from covernet.errors import CovernetError
from fleet import processreports
from fleet.atomicfile import write_atomic
from fleet.codecs import TIME_SCALE_RANGE
from fleet.errors import FleetError
from fleet.fleetfile import load
from fleet.zsession import ZenohUnavailableError, add_config_argument
from sitl.runner import Sitl, SitlOptions
from sitl.simulator import PHYSICS


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sitl",
        description=(
            "Simulate every vehicle of a fleet file as an ArduCopter-like MAVLink 2 endpoint: vehicle i has "
            "system id i, component 1, and listens on its own UDP port (mavlink_base_port + stride*(i-1)); any "
            "client that sends to that port gets its telemetry. The world's targets are served to the fleet's "
            "Zenoh router as the world/targets sensor."
        ),
    )
    parser.add_argument(
        "--fleet", type=Path, default=None, help="fleet file (TOML); default: deploy/fleet.toml"
    )
    parser.add_argument(
        "--speedup", type=float, default=1.0, help="simulation speed as a multiple of real time (default 1)"
    )
    parser.add_argument(
        "--physics",
        choices=PHYSICS,
        default="quad14",
        help="vehicle model (default quad14, the paper's 14-state model)",
    )
    parser.add_argument("--rate-hz", type=float, default=100.0, help="physics rate (default 100 Hz)")
    parser.add_argument(
        "--targets", type=Path, default=None, help="CSV file that replaces the world's targets"
    )
    parser.add_argument(
        "--no-world", action="store_true", help="do not connect to Zenoh or serve the world sensor"
    )
    parser.add_argument("--duration-s", type=float, default=None, help="stop after this much simulated time")
    add_config_argument(parser)
    parser.add_argument(
        "--zenoh-timeout-s",
        type=float,
        default=30.0,
        help="how long to wait for the Zenoh router (default 30 s)",
    )
    parser.add_argument(
        "--stats-json", type=Path, default=None, help="on exit, write the run's counters here"
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    log = logging.getLogger("sitl")
    # the stepping thread must not hold the GIL for 5 ms while a Zenoh query waits for it
    sys.setswitchinterval(0.0005)
    low, high = TIME_SCALE_RANGE
    if not (low <= args.speedup <= high):
        print(f"sitl: error: --speedup must lie in [{low:g}, {high:g}]", file=sys.stderr)
        return 2
    if not (10 <= args.rate_hz <= 1000):
        print("sitl: error: --rate-hz must lie in [10, 1000]", file=sys.stderr)
        return 2
    try:
        fleet = load(args.fleet)
        if args.targets is not None:
            fleet.targets(args.targets)  # validate now: a bad file is a one-line error
        options = SitlOptions(
            args.physics,
            args.rate_hz,
            args.speedup,
            not args.no_world,
            args.targets,
            args.zenoh_timeout_s,
            args.zenoh,
        )
        keys = [fleet.signing_key] * len(fleet.vehicles) if fleet.signing_key is not None else None
        sitl = Sitl(fleet, options, keys)
    except (FleetError, CovernetError) as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 1
    sitl.install_signal_handlers()
    try:
        if options.world:
            sitl.start_world()
        sitl.run(args.duration_s)
    except ZenohUnavailableError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        pass
    finally:
        stats = sitl.stats()
        sitl.close()
        log.info(
            "sitl: stopped after %.1f s of simulated time (%.3gx real time, %d overruns)",
            stats.sim_time_s,
            stats.real_time_factor,
            stats.overruns,
        )
        if args.stats_json is not None:
            write_atomic(args.stats_json, processreports.encode(stats))
    return 0


if __name__ == "__main__":
    sys.exit(main())
