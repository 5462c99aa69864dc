"""Command line of ``gcs``: the operator's ground station.

Exit codes: 0 done, 1 the command failed, 2 bad input (arguments, fleet file, target file),
130 interrupted.
"""

from __future__ import annotations

import argparse
import logging
import sys

from covernet.errors import CovernetError
from fleet.errors import FleetError
from fleet.zsession import ZenohUnavailableError
from gcs import drill, foxglovelayout, live, logreview, offline, secure

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gcs",
        description="covernet fleet ground station: plan, dry-run, fly and review coverage missions.",
        epilog="Run 'gcs COMMAND --help' for a command's options.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    offline.register(sub)
    live.register(sub)
    logreview.register(sub)
    secure.register(sub)
    drill.register(sub)
    foxglovelayout.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from gcs.console import log_format

    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format=log_format(), stream=sys.stderr
    )
    try:
        return int(args.func(args) or EXIT_OK)
    except ZenohUnavailableError as exc:
        print(f"gcs {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except (FleetError, CovernetError) as exc:
        print(f"gcs {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ValueError as exc:
        print(f"gcs {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"gcs {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:
        print(f"gcs {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
