"""``gcs log``: review a flight log — summary, plots, CSV export, repair.

Every command streams the log once (:class:`gcs.logread.LogScan`), reads live and dry-run logs
the same way, and reads a log cut short by a crash up to its last complete chunk, with a warning
naming what was cut. The model is :mod:`gcs.logmodel`, the judging :mod:`gcs.logsummary`, the
figures :mod:`gcs.plots` (the dry run's own), the CSV :mod:`gcs.logexport`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gcs import logread, plots, report
from gcs.logexport import csv_name, export_csv, flatten
from gcs.logmodel import FlightLog, Grid, grid_of, load
from gcs.logread import LogError
from gcs.logsummary import SUMMARY_FORMAT, summary_document, summary_text
from gcs.offline import agent_ids

__all__ = [
    "SUMMARY_FORMAT",
    "FlightLog",
    "Grid",
    "csv_name",
    "export_csv",
    "flatten",
    "grid_of",
    "load",
    "register",
    "summary_document",
    "summary_text",
    "write_plots",
]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def write_plots(
    log: FlightLog,
    out: Path,
    agents: list[int] | None = None,
    weights_agent: int | None = None,
) -> list[Path]:
    """The figures of ``gcs simulate --plot`` from a log (:func:`gcs.plots.flight_figures`)."""
    plan = log.plan()
    net = log.network
    if plan is None or net is None:
        raise LogError(f"{log.path}: no plan in the log: nothing to draw the flight against")
    t0, _ = log.coverage_start()
    grid = grid_of(log, t0)
    if grid is None:
        raise LogError(f"{log.path}: no agent state after coverage start: no flight to draw")
    try:
        plots.figure_agents(net, agents, weights_agent)
    except ValueError as exc:
        raise LogError(f"--agents/--weights: {exc}") from None
    boundary = (
        np.array(log.mission_info["boundary"], dtype=float)[:, :2]
        if net.dim == 2
        else net.leader_positions[:-1, :2]
    )
    shown = np.ones(net.n_agents, dtype=bool)
    shown[[a - 1 for a in grid.missing]] = False
    title = f"{log.meta.get('fleet')}: {net.n_agents} agents ({log.meta.get('source')} log)"
    return plots.flight_figures(
        out,
        plan,
        boundary,
        log.targets,
        grid.flight,
        title,
        agents,
        weights_agent,
        shown,
    )


# -------------------------------------------------------------------------------------- CLI


def _guarded(
    func: Callable[[argparse.Namespace], int],
) -> Callable[[argparse.Namespace], int]:
    """One line and exit 2 on a bad input, 1 on a failure to write; never a traceback for those."""

    def run(args: argparse.Namespace) -> int:
        name = f"gcs log {args.log_command}"
        try:
            return func(args)
        except LogError as exc:
            print(f"{name}: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except OSError as exc:
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            print(f"{name}: error: {where}{exc.strerror or exc}", file=sys.stderr)
            return EXIT_FAILED

    return run


def _warn(log: FlightLog) -> None:
    if log.warning is not None:
        print(log.warning, file=sys.stderr)


def cmd_summary(args: argparse.Namespace) -> int:
    log = load(args.file, progress=not args.quiet)
    _warn(log)
    doc = summary_document(log)
    if args.out is not None:
        report.write_json(doc, args.out)
    if args.json:
        data = report.encode_json(doc)  # UTF-8
        if hasattr(sys.stdout, "buffer"):
            sys.stdout.flush()
            sys.stdout.buffer.write(data)
            sys.stdout.buffer.flush()
        else:
            sys.stdout.write(data.decode())
    elif not args.quiet or args.out is None:
        print(summary_text(doc))
    return EXIT_OK


def cmd_plot(args: argparse.Namespace) -> int:
    log = load(args.file, progress=not args.quiet, links=False)
    _warn(log)
    written = write_plots(log, args.out, args.agents, args.weights)
    if not args.quiet:
        print(f"figures: {', '.join(str(p) for p in written)}", file=sys.stderr)
    return EXIT_OK


def cmd_export(args: argparse.Namespace) -> int:
    scan_rows = export_csv(args.file, args.csv, scene=args.scene, progress=not args.quiet)
    if not args.quiet:
        total = sum(scan_rows.values())
        print(f"{len(scan_rows)} CSV file(s), {total} rows -> {args.csv}", file=sys.stderr)
    return EXIT_OK


def cmd_repair(args: argparse.Namespace) -> int:
    src: Path = args.file
    dst: Path = args.out or src.with_name(src.name.removesuffix(".mcap") + ".repaired.mcap")
    result = logread.repair(src, dst, progress=not args.quiet)
    if result["warning"]:
        print(result["warning"], file=sys.stderr)
    if not args.quiet:
        what = "complete log rewritten" if result["complete"] else "repaired"
        print(f"{what}: {result['messages']} messages -> {dst}", file=sys.stderr)
    return EXIT_OK


def cmd_serve(args: argparse.Namespace) -> int:
    """``gcs log serve``: the log over the Foxglove WebSocket protocol until Ctrl-C (or, with
    ``--once``, its end)."""
    from gcs.logserve import serve

    return serve(args.file, args, "gcs log serve", once=args.once, quiet=args.quiet)


def speed_arg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value <= 1000:
        raise argparse.ArgumentTypeError(f"takes a factor in (0, 1000] (got {text!r})")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``gcs log`` and its subcommands to the ``gcs`` parser."""
    p = sub.add_parser(
        "log",
        help="review a flight log (MCAP): summary, plot, export, repair",
        description=(
            "Review a flight log written by gcs run/up --record or gcs simulate --record. Every command streams "
            "the file, works the same on live and dry-run logs, and reads a log cut short by a crash up to its "
            "last complete chunk (with a warning naming what was cut)."
        ),
    )
    logsub = p.add_subparsers(dest="log_command", metavar="LOGCOMMAND", required=True)

    s = logsub.add_parser(
        "summary",
        help="mission, convergence, separation, weights, links and events",
        description=(
            "Summarize a flight: mission, duration, each agent's final error to the plan, time to 0.5 m and "
            "0.1 m from coverage start, minimum separation (when, between whom), weight convergence, setpoint "
            "rate and link loss per vehicle, events. Times are seconds of simulation clock."
        ),
    )
    s.add_argument("file", type=Path, metavar="FILE", help="the flight log (.mcap)")
    s.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    s.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="JSON",
        help="also write the JSON summary here",
    )
    s.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    s.set_defaults(func=_guarded(cmd_summary))

    pl = logsub.add_parser(
        "plot",
        help="PNG figures in the style of the paper",
        description=(
            "Write map.png (targets, desired zones, desired and flown positions), error.png (the fleet's error "
            "envelope to the plan), positions.png (x and y of actual and desired positions, as the paper's "
            "Fig. 6) and weights.png (one follower's weights against their desired values, as Fig. 7)."
        ),
    )
    pl.add_argument("file", type=Path, metavar="FILE", help="the flight log (.mcap)")
    pl.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="DIR",
        help="folder for the PNG files",
    )
    pl.add_argument(
        "--agents",
        type=agent_ids,
        default=None,
        metavar="IDS",
        help="agents of positions.png (default 13,45,51)",
    )
    pl.add_argument(
        "--weights",
        type=int,
        default=None,
        metavar="ID",
        help="follower of weights.png (default 41)",
    )
    pl.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    pl.set_defaults(func=_guarded(cmd_plot))

    e = logsub.add_parser(
        "export",
        help="one CSV file per channel",
        description=(
            "Write one CSV per channel: log_time_ns first, then the message's fields flattened (a.b.0); the plan, "
            "the targets and the frame transforms get one row per agent, target or transform. The /scene/* "
            "channels (drawings for Foxglove) are left out unless --scene."
        ),
    )
    e.add_argument("file", type=Path, metavar="FILE", help="the flight log (.mcap)")
    e.add_argument(
        "--csv",
        type=Path,
        required=True,
        metavar="DIR",
        help="folder for the CSV files",
    )
    e.add_argument("--scene", action="store_true", help="export the /scene/* channels too")
    e.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    e.set_defaults(func=_guarded(cmd_export))

    r = logsub.add_parser(
        "repair",
        help="rewrite a log cut short by a crash as a complete, indexed file",
        description=(
            "Read everything recoverable from a log (a crash or kill leaves it without its summary and index) "
            "and write it as a complete, indexed MCAP file. The input is never replaced."
        ),
    )
    r.add_argument("file", type=Path, metavar="FILE", help="the flight log (.mcap)")
    r.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="FIXED",
        help="the repaired file (default FILE.repaired.mcap)",
    )
    r.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    r.set_defaults(func=_guarded(cmd_repair))

    from gcs.liveview import add_foxglove_arguments

    sv = logsub.add_parser(
        "serve",
        help="serve a log to Foxglove (WebSocket), with playback controls",
        description=(
            "Serve a flight log (live or dry run, whole or cut short) over the Foxglove WebSocket protocol with "
            "its time range, so that Foxglove's playback bar (play, pause, speed, seek) works: Open connection → "
            "Foxglove WebSocket → ws://HOST:PORT. It waits, paused at the start, until a viewer subscribes, then "
            "plays at --speed; after the end it stays, paused, until Ctrl-C (--loop: plays again; --once: exits)."
        ),
    )
    sv.add_argument("file", type=Path, metavar="FILE", help="the flight log (.mcap)")
    add_foxglove_arguments(sv)
    sv.add_argument(
        "--speed", type=speed_arg, default=1.0, metavar="X", help="log seconds per wall second (default 1)"
    )
    sv.add_argument("--loop", action="store_true", help="play again from the start at the end")
    sv.add_argument("--once", action="store_true", help="exit when the end has been played (scripts, tests)")
    sv.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    sv.set_defaults(func=_guarded(cmd_serve))
