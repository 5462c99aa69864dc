"""Benchmark of the coverage method (covernet): planning, follower decisions and the dry run.

Three fleets on the default square (-50, -50)..(50, 50) with the core at the origin:

* 3 layers, 57 agents (52 followers), 500 targets ``builtin("ellipse", seed=1)``;
* 6 layers, 1,461 agents (1,456 followers), 10^6 targets ``builtin("ellipse", seed=3)``;
* 8 layers, 13,125 agents (13,120 followers), the same 10^6 targets.

For each it measures (``time.perf_counter``, one warm-up before timing):

* planning (:func:`covernet.planning.plan`), median of several repeats, ms;
* one follower's decision (:class:`covernet.law.FollowerLaw`, ``solver="osqp"`` warm-started and
  ``solver="closed"``) called repeatedly with its in-neighbours' desired positions perturbed
  slightly at every call and the targets inside its desired zone as the observation, median µs;
* the whole fleet's decision (:meth:`covernet.law.FleetLaw.decide`) divided by the number of
  followers, µs per follower;
* the dry run (:func:`covernet.simulate.simulate`, 20 Hz, from ``reference_grid(network, 5.0)``
  at z = 10 m) as a multiple of real time: 20 s of flight for 57 agents, two ticks (0.1 s) for
  the big fleets, whose every tick costs seconds (fewer, or none, to fit ``--dry-run-budget-s``
  as estimated from the batched decide).

A big fleet's whole-fleet call costs seconds, so it is warmed up by a cheap call (every agent at
the core: degenerate zones, which still builds the lazy target grid) instead of a full repeat,
and its dry run relies on that warm-up. Memory is capped (``--memory-gb``) so that a call too big
for the machine fails with MemoryError, reported in the table, instead of waking the OOM killer.

Run: ``python -m bench.bench_method [--quick] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.benchutil import (
    cap_memory,
    default_memory_gb,
    format_seconds,
    machine_info,
    progress,
    summary,
    time_calls,
    verdict,
)
from bench.method_report import FleetReport, Row, render, to_json
from covernet import metrics
from covernet.gains import gains_from_poles
from covernet.law import STATE_OK, Decision, FleetLaw, FollowerLaw
from covernet.layout import reference_grid
from covernet.metrics import max_error
from covernet.network import Network, build_network
from covernet.planning import Plan, plan
from covernet.regeneration import Regenerator
from covernet.simulate import Flight, simulate
from covernet.targets import Targets, builtin
from covernet.zones import TargetIndex, planar

SQUARE = np.array([(-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0)])
CORE = np.zeros(2)
ALTITUDE_M = 10.0
GRID_SPACING_M = 5.0
RATE_HZ = 20.0
EPSILON = 1e-3
LEADER_POLES = [-2.5] * 4
FOLLOWER_POLES = [-3.5] * 4
#: Standard deviation of the per-call perturbation of neighbour (and fleet) positions, metres.
PERTURB_M = 0.01
SEED = 12345

GOAL_PLAN_57_MS = 5.0
GOAL_FLIGHT_57_S = 0.5
GOAL_PLAN_13120_S = 2.0


@dataclass(frozen=True)
class FleetSpec:
    """One benchmarked fleet and how hard to time it.

    Attributes:
        layers: follower layers ``M``.
        target_count, target_seed: of ``builtin("ellipse", ...)``.
        plan_repeats: timed calls of :func:`plan` (after one warm-up).
        single_calls: timed calls of :meth:`FollowerLaw.decide` per solver.
        batched_calls: timed calls of :meth:`FleetLaw.decide`.
        flight_s: dry-run flight time asked for, seconds.
        heavy: one whole-fleet call costs seconds: cheap warm-up, flight fitted to the budget.
        dry_run_budget_s: wall-time budget of a heavy fleet's dry run, seconds.
        plan_goal_ms: planning goal, ms (None: no goal).
        flight_goal_s: wall-time goal of the dry run, seconds (None: no goal).
    """

    layers: int
    target_count: int
    target_seed: int
    plan_repeats: int
    single_calls: int
    batched_calls: int
    flight_s: float
    heavy: bool
    dry_run_budget_s: float = math.inf
    plan_goal_ms: float | None = None
    flight_goal_s: float | None = None


# --- the fleets -----------------------------------------------------------------------------


def fleet_specs(quick: bool, big_flight_s: float, dry_run_budget_s: float) -> list[FleetSpec]:
    """The fleets to benchmark (only the 57-agent one with ``quick``)."""
    small = FleetSpec(
        layers=3,
        target_count=500,
        target_seed=1,
        plan_repeats=50,
        single_calls=2000,
        batched_calls=200,
        flight_s=20.0,
        heavy=False,
        plan_goal_ms=GOAL_PLAN_57_MS,
        flight_goal_s=GOAL_FLIGHT_57_S,
    )
    if quick:
        return [small]
    big = dict(
        target_count=1_000_000,
        target_seed=3,
        single_calls=2000,
        batched_calls=1,
        flight_s=big_flight_s,
        heavy=True,
        dry_run_budget_s=dry_run_budget_s,
    )
    return [
        small,
        FleetSpec(layers=6, plan_repeats=5, **big),
        FleetSpec(layers=8, plan_repeats=3, plan_goal_ms=GOAL_PLAN_13120_S * 1e3, **big),
    ]


def start_positions(network: Network) -> np.ndarray:
    """``(N, 3)`` the spawn grid at the leaders' altitude."""
    xy = reference_grid(network, GRID_SPACING_M)
    return np.column_stack([xy, np.full(len(xy), ALTITUDE_M)])


# --- measurements ---------------------------------------------------------------------------


def bench_plan(network: Network, targets: Targets, spec: FleetSpec) -> tuple[Row, Plan]:
    """Planning time, median of ``spec.plan_repeats`` after one warm-up."""
    result: list[Plan] = []
    samples = time_calls(lambda _k: result.append(plan(network, targets)), spec.plan_repeats, None)
    stats = summary(samples)
    ms = stats["median_s"] * 1e3
    goal = f"< {format_seconds(spec.plan_goal_ms / 1e3)}" if spec.plan_goal_ms is not None else ""
    spread = f"min {format_seconds(stats['min_s'])}, max {format_seconds(stats['max_s'])}"
    row = Row(
        "plan",
        ms,
        "ms",
        f"median of {spec.plan_repeats} ({spread})",
        goal,
        verdict(ms, spec.plan_goal_ms),
        stats,
    )
    return row, result[-1]


def pick_follower(the_plan: Plan) -> int:
    """A representative follower: of the deepest layer, with the median count of targets in its
    desired zone among those whose zone is not empty."""
    net = the_plan.network
    rows = net.layer_rows(net.n_layers)
    rows = rows[the_plan.zone_counts[rows] > 0]
    order = rows[np.argsort(the_plan.zone_counts[rows], kind="stable")]
    return int(net.first_follower + order[len(order) // 2])


def observation(index: TargetIndex, zone: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The targets inside one zone ``(n+1, n)``: points ``(K, n)`` and intensities ``(K,)``."""
    hits = index.query(zone[None])
    return index.points[hits.index], index.intensity[hits.index]


def bench_single(
    the_plan: Plan, index: TargetIndex, regenerator: Regenerator, spec: FleetSpec, rng: np.random.Generator
) -> list[Row]:
    """One follower deciding repeatedly, for each solver: median µs per call."""
    net = the_plan.network
    agent = pick_follower(the_plan)
    nbrs = np.array(net.neighbours_of(agent))
    desired = the_plan.desired_positions[nbrs - 1]
    points, intensity = observation(index, desired[:, : net.dim])
    calls = spec.single_calls
    inputs = desired[None] + rng.normal(0.0, PERTURB_M, (calls + 1, *desired.shape))  # +1: warm-up
    rows = []
    for solver in ("osqp", "closed"):
        law = FollowerLaw(net.dim, EPSILON, solver=solver)
        decisions: list[Decision] = []

        def decide(k: int, law: FollowerLaw = law, out: list[Decision] = decisions) -> None:
            out.append(law.decide(inputs[k], points, intensity, regenerator))

        stats = summary(time_calls(decide, calls, None))
        not_ok = sum(d.state != STATE_OK for d in decisions)
        unsolved = sum(not d.solver_ok for d in decisions)
        detail = (
            f"agent {agent}, {len(points)} targets, median of {calls} (p90 {format_seconds(stats['p90_s'])})"
        )
        if solver == "osqp":
            detail += f", {law.disagreements} QP/closed disagreements, {unsolved} unsolved"
        if not_ok:
            detail += f", {not_ok} zones not ok"
        raw = dict(stats, agent=agent, zone_targets=len(points), disagreements=law.disagreements)
        raw.update(unsolved=unsolved, not_ok=not_ok)
        rows.append(Row(f"decide, single, {solver}", stats["median_s"] * 1e6, "µs", detail, raw=raw))
    return rows


def bench_batched(
    the_plan: Plan,
    index: TargetIndex,
    regenerator: Regenerator,
    spec: FleetSpec,
    rng: np.random.Generator,
) -> Row:
    """The whole fleet deciding at once (desired positions perturbed per call): µs per follower."""
    net = the_plan.network
    n_f = len(net.in_neighbours)
    law = FleetLaw(net, index, regenerator, EPSILON)
    base = the_plan.desired_positions
    leaders = net.leader_positions
    calls = spec.batched_calls + 1  # +1: warm-up
    inputs = base[None] + rng.normal(0.0, PERTURB_M, (calls, *base.shape))

    def decide(k: int) -> None:
        law.decide(inputs[k], leaders)

    if spec.heavy:
        collapsed = np.repeat(net.leader_positions[-1:], net.n_agents, axis=0)

        def warm_up() -> object:
            return law.decide(collapsed, leaders)

        progress(f"  FleetLaw.decide on {n_f:,} followers (seconds to a minute, and memory)")
        how = f"{spec.batched_calls} call after a degenerate-zone warm-up"
    else:
        warm_up = None
        how = f"median of {spec.batched_calls}"
    samples = time_calls(decide, spec.batched_calls, warm_up)
    stats = summary(samples)
    per = stats["median_s"] / n_f * 1e6
    detail = f"{how}: {format_seconds(stats['median_s'])} for {n_f:,} followers"
    return Row("decide, batched (FleetLaw)", per, "µs/follower", detail, raw=dict(stats, followers=n_f))


def bench_lloyd(
    the_plan: Plan, pts: np.ndarray, intensity: np.ndarray, rng: np.random.Generator
) -> list[Row]:
    """One step of the centralized baseline (discrete Lloyd: every target to its nearest agent,
    every agent to its cell's weighted centroid), which needs every agent's position, against
    the paper's law, which needs n + 1 in-neighbours'. The step's cost is the whole fleet's;
    one agent computing its own cell alone pays about the same, since finding which targets
    are nearest to it means comparing them with every agent."""
    net = the_plan.network
    agents = the_plan.desired_positions[:, : net.dim] + rng.normal(0.0, PERTURB_M, (net.n_agents, net.dim))
    calls = 5 if len(pts) > 100_000 else 30

    def step(_: int) -> None:
        metrics.lloyd(pts, intensity, agents, iterations=1)

    stats = summary(time_calls(step, calls, None))
    per = stats["median_s"] / net.n_agents * 1e6
    return [
        Row(
            "Lloyd step, whole fleet (centralized)",
            per,
            "µs/agent",
            f"median of {calls}: {format_seconds(stats['median_s'])} for {net.n_agents:,} agents and {len(pts):,} targets; "
            f"each agent needs all {net.n_agents - 1:,} others' positions (the law: {net.dim + 1})",
            raw=dict(
                stats,
                agents=net.n_agents,
                positions_needed=net.n_agents - 1,
                law_positions_needed=net.dim + 1,
            ),
        )
    ]


def fit_flight(spec: FleetSpec, tick_s: float | None) -> tuple[float, str]:
    """The flight to dry-run: ``spec.flight_s``, shortened for a heavy fleet so that its ticks
    (one whole-fleet decision each, ``tick_s``) fit the budget.

    Returns:
        Flight seconds (0: skip) and a note on the shortening ("" if none).
    """
    if not spec.heavy or tick_s is None:
        return spec.flight_s, ""
    budget = spec.dry_run_budget_s
    affordable_steps = math.floor(budget / tick_s) - 1  # simulate decides steps + 1 times
    steps = min(round(spec.flight_s * RATE_HZ), affordable_steps)
    if steps < 1:
        return 0.0, f"a tick ~ {format_seconds(tick_s)}, 2 do not fit the {budget:g} s budget"
    flight = steps / RATE_HZ
    note = "" if flight >= spec.flight_s else f"shortened from {spec.flight_s:g} s to fit {budget:g} s"
    return flight, note


def bench_flight(
    network: Network, the_plan: Plan, targets: Targets, spec: FleetSpec, tick_s: float | None
) -> list[Row]:
    """The dry run: flight seconds per wall second (``simulate`` builds its own index and
    regenerator, so they are in the wall time), plus the wall time itself when it has a goal."""
    flight_s, note = fit_flight(spec, tick_s)
    if flight_s <= 0:
        estimate = f"; est. {1.0 / (RATE_HZ * tick_s):.2g}x from the batched decide" if tick_s else ""
        return [Row("dry run", None, "x real time", f"skipped: {note}{estimate}")]
    start = start_positions(network)
    leader_gains = gains_from_poles(LEADER_POLES)
    follower_gains = gains_from_poles(FOLLOWER_POLES)

    def report(fraction: float) -> None:
        progress(f"  dry run {fraction:4.0%}")

    def fly(verbose: bool) -> Flight:
        return simulate(
            network,
            targets,
            leader_gains,
            start,
            duration_s=flight_s,
            rate_hz=RATE_HZ,
            epsilon=EPSILON,
            progress=report if verbose else None,
            follower_gains=follower_gains,
        )

    if spec.heavy:
        progress(f"  dry run of {flight_s:g} s of flight (warmed up by the batched decide)")
    else:
        fly(verbose=False)  # warm-up: the same flight
    t0 = time.perf_counter()
    flight = fly(verbose=spec.heavy)
    wall = time.perf_counter() - t0
    err = float(max_error(flight.positions, the_plan.desired_positions)[-1])
    ticks = len(flight.t_s)
    detail = f"{format_seconds(wall)} wall, {ticks} ticks of {format_seconds(wall / ticks)}"
    detail += f", final max |r-p| {err:.2g} m"
    if note:
        detail += f"; {note}"
    raw = {"flight_s": flight_s, "wall_s": wall, "ticks": ticks, "final_max_error_m": err}
    rows = [Row(f"dry run, {flight_s:g} s flight", flight_s / wall, "x real time", detail, raw=raw)]
    if spec.flight_goal_s is not None:
        goal = f"< {spec.flight_goal_s:g} s"
        rows.append(
            Row("dry run, wall", wall, "s", "the same flight", goal, verdict(wall, spec.flight_goal_s))
        )
    return rows


def guarded(metric: str, unit: str, work: Callable[[], list[Row]]) -> list[Row]:
    """Run one measurement; a MemoryError becomes a row that says so."""
    try:
        return work()
    except MemoryError as exc:
        progress(f"  {metric}: out of memory ({exc})")
        return [Row(metric, None, unit, f"out of memory under the cap ({str(exc)[:60]})")]


def bench_fleet(spec: FleetSpec, rng: np.random.Generator) -> FleetReport:
    """Every measurement on one fleet."""
    network = build_network(SQUARE, CORE, spec.layers, altitude_m=ALTITUDE_M)
    n_f = len(network.in_neighbours)
    label = f"{network.n_agents:,} agents"
    progress(f"fleet of {label} ({spec.layers} layers, {n_f:,} followers), {spec.target_count:,} targets")
    targets = builtin("ellipse", count=spec.target_count, seed=spec.target_seed)
    report = FleetReport(label, spec.layers, network.n_agents, n_f, len(targets))
    progress(f"  planning: 1 + {spec.plan_repeats} calls")
    plan_row, the_plan = bench_plan(network, targets, spec)
    report.rows.append(plan_row)
    pts = planar(targets.positions, network.dim)
    index = TargetIndex(pts, targets.intensity)
    regenerator = Regenerator(pts, targets.intensity)
    progress(f"  single-follower decisions: 2 x {spec.single_calls} calls")
    report.rows.extend(bench_single(the_plan, index, regenerator, spec, rng))
    batched = guarded(
        "decide, batched (FleetLaw)",
        "µs/follower",
        lambda: [bench_batched(the_plan, index, regenerator, spec, rng)],
    )
    report.rows.extend(batched)
    progress("  one Lloyd step (the centralized baseline)")
    report.rows.extend(
        guarded(
            "Lloyd step, whole fleet (centralized)",
            "µs/agent",
            lambda: bench_lloyd(the_plan, pts, targets.intensity, rng),
        )
    )
    tick_s = batched[0].raw.get("median_s")
    if tick_s is None and spec.heavy:
        report.rows.append(Row("dry run", None, "x real time", "skipped: the batched decide did not run"))
    else:
        flight_rows = guarded(
            "dry run", "x real time", lambda: bench_flight(network, the_plan, targets, spec, tick_s)
        )
        report.rows.extend(flight_rows)
    return report


# --- output ---------------------------------------------------------------------------------


# --- entry point ----------------------------------------------------------------------------


def main(
    quick: bool = False,
    json_path: Path | None = None,
    big_flight_s: float = 0.1,
    dry_run_budget_s: float = 60.0,
    memory_gb: float | None = None,
) -> int:
    """Run the benchmark, print the table to stdout and optionally write JSON.

    Args:
        quick: only the 57-agent fleet.
        json_path: where to write the JSON report (None: nowhere).
        big_flight_s: flight time asked of the big fleets' dry runs, seconds.
        dry_run_budget_s: wall-time budget of one big fleet's dry run, seconds.
        memory_gb: address-space cap, GiB (None: 80 % of the memory available at the start).

    Returns:
        The exit status: 0, also when goals are missed (the table says so).
    """
    memory = cap_memory(memory_gb if memory_gb is not None else default_memory_gb())
    machine = machine_info()
    rng = np.random.default_rng(SEED)
    reports = [bench_fleet(spec, rng) for spec in fleet_specs(quick, big_flight_s, dry_run_budget_s)]
    progress("done")
    print(render(machine, memory, reports))
    if json_path is not None:
        json_path.write_text(json.dumps(to_json(machine, memory, reports), indent=2) + "\n", encoding="utf-8")
        progress(f"wrote {json_path}")
    return 0


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line."""
    parser = argparse.ArgumentParser(
        prog="bench_method",
        description="Time covernet's planning, follower decisions and dry run on 57, 1,461 and 13,125 agents.",
    )
    parser.add_argument("--quick", action="store_true", help="only the 57-agent fleet (a few seconds)")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON to PATH")
    parser.add_argument(
        "--big-flight-s",
        type=float,
        default=0.1,
        metavar="S",
        help="flight time of the big fleets' dry runs, seconds (default 0.1: one tick costs ~10-30 s;"
        " shortened to fit the budget)",
    )
    parser.add_argument(
        "--dry-run-budget-s",
        type=float,
        default=60.0,
        metavar="S",
        help="wall-time budget of one big fleet's dry run, seconds (default 60)",
    )
    parser.add_argument(
        "--memory-gb",
        type=float,
        metavar="GB",
        help="address-space cap, GiB, so an oversized call fails cleanly (default: 80%% of available RAM)",
    )
    return parser.parse_args(argv)


if __name__ == "__main__":
    args = parse_args()
    sys.exit(main(args.quick, args.json, args.big_flight_s, args.dry_run_budget_s, args.memory_gb))
