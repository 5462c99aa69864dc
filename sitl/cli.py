"""Command line of ``sitl`` (the vehicle fleet is issue 3; this entry point only reserves it)."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="sitl", description="A fleet of MAVLink quadcopters in one process."
    )
    parser.add_argument("--fleet", help="fleet file (TOML)")
    parser.add_argument("--speedup", type=float, default=1.0, help="simulation speed factor")
    parser.parse_args(argv)
    print("sitl: the simulated vehicle fleet is not implemented yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
