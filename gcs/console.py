"""What the live commands (``gcs run``, ``gcs up``, ``gcs status``, ``gcs drill``) share at the
operator's terminal: Ctrl-C and SIGTERM, the progress line, the status table, and the
``--fleet`` and ``--record`` options with the flight log's notes.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from fleet.fleetfile import Fleet
from fleet.states import BridgeStatus
from gcs.recorder import FlightRecorder

if TYPE_CHECKING:
    from gcs.daemon import GroundStation
    from gcs.liveview import LiveView

# the live commands' logger: their lines say gcs.live whichever module sends them
log = logging.getLogger("gcs.live")

#: The ``--fleet`` option's help of the live commands.
FLEET_HELP = "fleet file (TOML); default: the built-in mission deploy/fleet.toml"


def on_signals(handler: Callable[[], None]) -> None:
    """Call ``handler()`` on SIGINT and SIGTERM (logging the signal's name) instead of raising."""

    def on_signal(signum, _frame) -> None:
        log.info("%s", signal.Signals(signum).name)
        handler()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)


#: On a terminal: back to the start of the line and clear it (the progress line is redrawn).
CLEAR_LINE = "\r\033[K"


def on_terminal() -> bool:
    """Whether stderr is a terminal (progress updates in place) rather than a pipe or a file."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def say(text: str) -> None:
    """A line on stderr that replaces the progress line on a terminal."""
    print((CLEAR_LINE if on_terminal() else "") + text, file=sys.stderr, flush=True)


def log_format() -> str:
    """The commands' logging format: on a terminal each record first clears the progress line."""
    return (CLEAR_LINE if on_terminal() else "") + "%(asctime)s %(levelname)s %(name)s: %(message)s"


def print_status(gs: GroundStation) -> None:
    """The progress line on stderr: simulated time, stage, phase, links and bridges up, the
    worst distance to the plan (metres) and the convergence time (simulated seconds). On a
    terminal it updates in place; piped, it is one line each time."""
    s = gs.status()
    rows = s["agents"]
    active = sum(1 for r in rows if r["bridge"] == BridgeStatus.ACTIVE)
    errs = [r["to_plan_m"] for r in rows if r["to_plan_m"] is not None]
    line = (
        f"[{s['sim_time_s']:8.1f} s] stage {s['stage']:<9} phase {s['phase']:<8} "
        f"links {sum(r['link'] == 'ok' for r in rows)}/{len(rows)} bridges active {active}/{len(rows)} "
        f"worst to plan {max(errs) if errs else float('nan'):7.2f} m"
        + (f"  converged at {s['converged_s']:.2f} s" if s["converged_s"] is not None else "")
    )
    if on_terminal():
        width = shutil.get_terminal_size((120, 24)).columns
        sys.stderr.write(CLEAR_LINE + line[: max(20, width - 1)])
        sys.stderr.flush()
    else:
        print(line, file=sys.stderr, flush=True)


def status_table(s: dict) -> str:
    """``gcs status``'s table of a status document (:func:`gcs.fleetstatus.fleet_status`): a
    header line, one line per agent and the last 8 events."""
    lines = [
        f"fleet {s['fleet']}  mission v{s['mission_version']}  phase {s['phase']}  stage {s['stage']}  "
        f"t {s['sim_time_s']:.1f} s  coverage {s['coverage_time_s']} s  converged {s['converged_s']}  "
        f"rejected payloads {s['rejected_payloads']}",
        f"{'id':>4} {'role':<8} {'link':<5} {'Hz':>5} {'mode':>9} {'arm':<3} {'bridge':<10} {'to sp m':>8} {'to plan m':>9} {'zone':<14} {'batt':>4}",
    ]
    for r in s["agents"]:
        lines.append(
            f"{r['id']:>4} {r['role']:<8} {r['link']:<5} {r['link_rate_hz']:>5.1f} {r['mode']:>9} {'yes' if r['armed'] else 'no':<3} "
            f"{r['bridge']:<10} {num(r['to_setpoint_m']):>8} {num(r['to_plan_m']):>9} {r['zone']!s:<14} {r['battery_pct']:>4}"
        )
    for e in s["events"][-8:]:
        lines.append(f"  [{e['t_s']:8.2f} s] {e['kind']}: {e['text']}")
    return "\n".join(lines)


def _badness(row: dict) -> tuple:
    """Sort key, worst first: a lost link, a bridge not active, then the distance to the plan."""
    return (
        row["link"] == "ok",
        row["bridge"] == BridgeStatus.ACTIVE,
        -(row["to_plan_m"] if row["to_plan_m"] is not None else float("inf")),
        row["id"],
    )


def compact_status_table(s: dict, columns: int = 100, lines: int = 24) -> str:
    """``gcs status --watch``'s table: a header, the worst agents first (a lost link, a bridge
    not active, the farthest from the plan) as many as fit ``lines`` rows of ``columns``
    characters, a line for the rest, and the last events that fit."""
    rows = sorted(s["agents"], key=_badness)
    active = sum(1 for r in rows if r["bridge"] == BridgeStatus.ACTIVE)
    links = sum(1 for r in rows if r["link"] == "ok")
    errs = [r["to_plan_m"] for r in rows if r["to_plan_m"] is not None]
    head = [
        f"{s['fleet']} v{s['mission_version']} {s['phase']}/{s['stage']} t {s['sim_time_s']:.1f} s "
        f"links {links}/{len(rows)} active {active}/{len(rows)} "
        f"worst {max(errs) if errs else float('nan'):.2f} m"
        + (f" converged {s['converged_s']:.2f} s" if s.get("converged_s") is not None else ""),
        f"{'id':>4} {'role':<8} {'link':<4} {'Hz':>5} {'mode':<9} {'bridge':<9} {'to plan':>8} {'zone':<12}",
    ]
    events = [f"[{e['t_s']:7.1f}] {e['kind']}: {e['text']}" for e in s["events"][-3:]]
    room = max(1, lines - len(head) - len(events) - 2)
    body = [
        f"{r['id']:>4} {r['role'][:8]:<8} {r['link'][:4]:<4} {r['link_rate_hz']:>5.1f} {r['mode'][:9]:<9} "
        f"{r['bridge'][:9]:<9} {num(r['to_plan_m']):>8} {str(r['zone'])[:12]:<12}"
        for r in rows[:room]
    ]
    if len(rows) > room:
        body.append(f"  ... {len(rows) - room} more, each nearer its plan")
    return "\n".join(line[:columns] for line in (*head, *body, *events))


def num(value: float | None) -> str:
    """A figure to 3 decimals, ``-`` for None."""
    return "-" if value is None else f"{value:.3f}"


def add_record_argument(parser: argparse.ArgumentParser) -> None:
    """The ``--record FILE.mcap`` option."""
    parser.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="FILE.mcap",
        help="record the flight (MCAP, flushed every second; review it with gcs log)",
    )


def open_recorder(path: Path | None, fleet: Fleet, live: LiveView | None = None) -> FlightRecorder | None:
    """The flight recorder of ``--record path`` and the live view (None with neither), the
    file announced on stderr."""
    if path is None and live is None:
        return None
    rec = FlightRecorder(path, fleet, source="live", live=live)
    if path is not None:
        print(f"gcs: recording the flight to {path}", file=sys.stderr)
    return rec


def close_recorder(rec: FlightRecorder | None) -> None:
    """Close the flight log, if any, and say on stderr what it holds (messages, MB, dropped)."""
    if rec is not None and rec.path is not None:
        rec.close()
        st = rec.stats()
        print(
            f"gcs: flight log {rec.path}: {st['messages']} messages, {st['bytes'] / 1e6:.1f} MB"
            + (f", {st['dropped']} not recorded" if st.get("dropped") else ""),
            file=sys.stderr,
        )
