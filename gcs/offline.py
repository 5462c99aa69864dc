"""``gcs plan`` and ``gcs simulate``: plan a mission and dry-run it, with no network."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from covernet.metrics import STILL_WINDOW_S
from covernet.planning import Plan
from covernet.shaping import VEHICLE
from covernet.simulate import Flight
from covernet.targets import Targets
from fleet.documents import Unsettled
from fleet.fleetfile import Fleet, load
from fleet.ids import parse_ids
from gcs import dryrunlog, plots, report
from gcs.mission import fly, plan_for
from gcs.progress import Progress
from gcs.simstream import open_stream

#: ``gcs simulate --vehicle-model``: the autopilot's target shaping of each.
VEHICLE_MODELS = {"arducopter": VEHICLE, "paper": None}


def add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--fleet",
        type=Path,
        default=None,
        help="fleet file (TOML); default: the built-in mission deploy/fleet.toml",
    )
    parser.add_argument(
        "--targets",
        type=Path,
        default=None,
        help="CSV file (x,y,z,intensity) that replaces the world's targets",
    )
    parser.add_argument("--json", type=Path, required=True, help="where to write the result (JSON)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress or summary on stderr")


def make_plan(fleet: Fleet, targets: Targets) -> tuple[Plan, float]:
    """The mission's plan (:func:`gcs.mission.plan_for`) and the seconds it took."""
    started = time.perf_counter()
    result = plan_for(fleet, targets)
    return result, time.perf_counter() - started


def cmd_plan(args: argparse.Namespace) -> int:
    fleet = load(args.fleet)
    targets = fleet.targets(args.targets)
    result, elapsed = make_plan(fleet, targets)
    doc = report.plan_document(fleet, result, targets, elapsed, plan_for(fleet, targets, keep_clear=False))
    report.write_json(doc, args.json)
    if not args.quiet:
        p = doc.plan
        sep = p.separation
        print(
            f"planned {fleet.network.n_agents} agents on {len(targets)} targets in {p.time_ms:.1f} ms; "
            f"smallest desired weight {p.min_desired_weight:.4f}; closest pair {sep.min_pair_m:.2f} m "
            f"(agents {sep.min_pair[0]} and {sep.min_pair[1]}); "
            f"{len(p.regenerated_zones)} regenerated zone(s) -> {args.json}",
            file=sys.stderr,
        )
        for note in report.plan_notes(doc.plan, doc.agents, doc.mission):
            print(note, file=sys.stderr)
        if doc.targets.outside_polytope:
            print(
                f"warning: {doc.targets.outside_polytope} target(s) lie outside the leading polytope and are never covered",
                file=sys.stderr,
            )
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    fleet = load(args.fleet)
    if args.plot is not None:
        try:
            plots.figure_agents(fleet.network, args.plot_agents, args.weights_agent)
        except ValueError as exc:
            raise ValueError(f"--plot-agents/--weights-agent: {exc}") from None
    targets = fleet.targets(args.targets)
    result, plan_elapsed = make_plan(fleet, targets)
    m = fleet.mission
    stream = None if args.foxglove is None else open_stream(args, fleet, result, targets)
    progress = Progress("dry run", enabled=not args.quiet and stream is None)
    try:
        flight = fly(
            fleet,
            targets,
            args.duration_s,
            shaping=VEHICLE_MODELS[args.vehicle_model],
            progress=progress,
            on_tick=None if stream is None else stream.tick,
        )
        if stream is not None:
            stream.end(flight)
    except BaseException:
        if stream is not None:
            stream.close()
        raise
    doc = report.simulate_document(
        fleet,
        result,
        targets,
        plan_elapsed,
        flight,
        m.setpoint_rate_hz,
        plan_for(fleet, targets, keep_clear=False),
        vehicle_model=args.vehicle_model,
    )
    report.write_json(doc, args.json)
    f = doc.flight
    progress.done(f"{f.duration_s:.1f} s of flight, {f.real_time_factor:.0f}x real time")
    if args.record is not None:
        stats = dryrunlog.record_dry_run(args.record, fleet, result, targets, flight)
        if not args.quiet:
            print(
                f"flight log: {stats['messages']} messages, {stats['bytes'] / 1e6:.2f} MB -> {args.record}",
                file=sys.stderr,
            )
    if args.plot is not None:
        written = write_plots(
            args.plot,
            fleet,
            result,
            targets,
            flight,
            args.plot_agents,
            args.weights_agent,
        )
        if not args.quiet:
            print(f"figures: {', '.join(str(p) for p in written)}", file=sys.stderr)
    if not args.quiet:
        for note in report.plan_notes(doc.plan, doc.agents, doc.mission):
            print(note, file=sys.stderr)
        c5, c1 = f.converged_0p5_s, f.converged_0p1_s
        print(
            f"converged to 0.5 m at {_fmt_s(c5)}, to 0.1 m at {_fmt_s(c1)}; final max error {f.final_max_error_m:.3g} m; "
            f"min separation {f.min_separation_m:.2f} m (agents {f.min_separation.agents[0]} and "
            f"{f.min_separation.agents[1]} at {f.min_separation.t_s:.2f} s); "
            f"locational cost {f.locational_cost:.3f} (Lloyd {f.lloyd_locational_cost:.3f}) -> {args.json}",
            file=sys.stderr,
        )
        if f.unsettled:
            print(unsettled_note(f.unsettled, f.duration_s), file=sys.stderr)
    if stream is not None:
        stream.serve_until_interrupted()
    return 0


def unsettled_note(unsettled: list[Unsettled], duration_s: float, shown: int = 6) -> str:
    """One line on the agents a flight left off their plan: how many, how many are stalled (no
    longer closing on it), the worst ones."""
    stalled = sum(u.stalled for u in unsettled)
    worst = ", ".join(
        f"agent {u.agent} {u.to_plan_m:.2f} m{' (stalled)' if u.stalled else ''}" for u in unsettled[:shown]
    )
    more = f", and {len(unsettled) - shown} more" if len(unsettled) > shown else ""
    why = (
        f", {stalled} of them no longer closing on it (over the last {STILL_WINDOW_S:g} s)" if stalled else ""
    )
    return f"not settled: {len(unsettled)} agent(s) more than 0.1 m from their plan after {duration_s:.0f} s{why}: {worst}{more}"


def _fmt_s(value: float | None) -> str:
    return "never" if value is None else f"{value:.2f} s"


def write_plots(
    out: Path,
    fleet: Fleet,
    result: Plan,
    targets: Targets,
    flight: Flight,
    agents: list[int] | None = None,
    weights_agent: int | None = None,
) -> list[Path]:
    """The dry run's figures (:func:`gcs.plots.flight_figures`)."""
    net = fleet.network
    boundary = fleet.mission.boundary[:, :2] if net.dim == 2 else net.leader_positions[:-1, :2]
    title = f"{fleet.name}: {net.n_agents} agents on {targets.name}"
    return plots.flight_figures(out, result, boundary, targets, flight, title, agents, weights_agent)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan",
        help="Algorithm 1: desired positions and weights (no network)",
        description=(
            "Plan a mission: every follower's desired position (the mass centroid of the targets in the simplex of its "
            "in-neighbours' desired positions) and desired weights, written as JSON."
        ),
    )
    add_common(p)
    p.set_defaults(func=cmd_plan)
    s = sub.add_parser(
        "simulate",
        help="dry-run the whole fleet in process (no network)",
        description=(
            "Plan the mission, then fly every agent on the exact discretization of the 4th-order closed loop from its spawn "
            "position at mission altitude, every follower deciding from its in-neighbours' actual positions and the targets "
            "in its zone. Writes the plan and the flight's metrics as JSON."
        ),
    )
    add_common(s)
    s.add_argument(
        "--duration-s",
        type=_positive,
        default=20.0,
        help="flight time in seconds (default 20)",
    )
    s.add_argument(
        "--vehicle-model",
        choices=sorted(VEHICLE_MODELS),
        default="arducopter",
        help=(
            "arducopter (default): each autopilot shapes its target as ArduCopter's position controller does, "
            "with the sitl's limits (10 m/s, 5 m/s²), as the sitl's vehicles do and as the separation assumes; "
            "paper: the paper's 4th-order loop on the raw setpoint (no speed or acceleration limit, up to ~28 m/s; "
            "the separation's guarantees do not hold)"
        ),
    )
    s.add_argument(
        "--plot",
        type=Path,
        default=None,
        metavar="DIR",
        help="write PNG figures (map, error, positions, weights) here",
    )
    s.add_argument(
        "--plot-agents",
        type=agent_ids,
        default=None,
        metavar="IDS",
        help="agents for the positions figure (default 13,45,51)",
    )
    s.add_argument(
        "--weights-agent",
        type=int,
        default=None,
        metavar="ID",
        help="follower for the weights figure (default 41)",
    )
    s.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="FILE.mcap",
        help="write the dry run as a flight log (MCAP; review it with gcs log)",
    )
    from gcs.liveview import add_foxglove_arguments
    from gcs.logreview import speed_arg

    add_foxglove_arguments(s, default=None)
    s.add_argument(
        "--speed",
        type=speed_arg,
        default=1.0,
        metavar="X",
        help="with --foxglove: the dry run is streamed at this many simulated seconds per wall second, "
        "or as fast as it is computed if that is slower (default 1)",
    )
    s.set_defaults(func=cmd_simulate)


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (value > 0 and np.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a positive number (got {text})")
    if value > 3600:
        raise argparse.ArgumentTypeError("at most 3600 s of flight")
    return value


#: The argparse type of every agent list (13,45,51 or 40-45).
agent_ids = parse_ids
