"""Command line of ``agent-bridge`` (the live bridge is issue 4; this entry point only reserves it)."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="agent-bridge", description="One vehicle's companion computer.")
    parser.add_argument("--id", type=int, help="agent id")
    parser.add_argument("--mavlink", help="pymavlink connection URL")
    parser.add_argument("--zenoh", help="Zenoh config file")
    parser.parse_args(argv)
    print("agent-bridge: the live bridge is not implemented yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
