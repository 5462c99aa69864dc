"""The JSON documents of ``gcs plan`` and ``gcs simulate`` (and, in their shape, ``gcs up``).

One module builds them so every command reports a plan and a flight the same way. The
documents are the Structs of :mod:`fleet.documents` (their one definition, and their JSON
schemas'); :func:`write_json` writes them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from covernet import metrics, placement
from covernet.network import ROLE_FOLLOWER
from covernet.planning import Plan
from covernet.simulate import Flight
from covernet.targets import Targets
from covernet.zones import TargetIndex, planar
from fleet.atomicfile import write_atomic
from fleet.codecbase import ENCODER
from fleet.documents import (
    PLAN_FORMAT,
    SIMULATE_FORMAT,
    Algorithm1Summary,
    Approach,
    FlightMetrics,
    FlightWeights,
    FlownAgent,
    Gains,
    MissionSection,
    PartlyRegenerated,
    PlanAgent,
    PlanDocument,
    PlanSection,
    PlanSeparation,
    Regenerated,
    SeparationSection,
    SimulateDocument,
    TargetsSection,
    Unsettled,
)
from fleet.fleetfile import Fleet
from gcs.braking import BRAKING_PARAM

#: A follower's weights count as converged once every one is within this of its desired value.
WEIGHT_TOLERANCE = 0.01


def _round(value: float | None, digits: int = 9) -> float | None:
    if value is None or not np.isfinite(value):
        return None
    return round(float(value), digits)


def _vec(values: np.ndarray) -> list[float]:
    return [round(float(v), 9) for v in values]


def mission_section(fleet: Fleet) -> MissionSection:
    """What the mission is: geometry, network size and law."""
    m = fleet.mission
    net = fleet.network
    return MissionSection(
        dimension=m.dim,
        n_agents=net.n_agents,
        n_boundary=net.n_boundary,
        n_followers=len(net.in_neighbours),
        layers=m.layers,
        boundary=[_vec(v) for v in m.boundary],
        core=_vec(m.core),
        altitude_m=m.altitude_m,
        epsilon=m.epsilon,
        centroid=m.centroid,
        setpoint_rate_hz=m.setpoint_rate_hz,
        gains=Gains(
            leaders=_vec(m.leader_gains.as_array()),
            followers=_vec(m.follower_gains.as_array()),
        ),
        separation=None if m.separation is None else SeparationSection(**dataclasses.asdict(m.separation)),
    )


def targets_section(fleet: Fleet, targets: Targets, plan: Plan) -> TargetsSection:
    """Where the targets came from and how many the network can see."""
    zones = plan.desired_zones()[..., : fleet.mission.dim]
    layer1 = fleet.network.layer_rows(1)
    index = TargetIndex(planar(targets.positions, fleet.mission.dim), targets.intensity)
    hits = index.query(zones[layer1])
    covered = np.unique(hits.index)
    return TargetsSection(
        source=targets.name,
        count=len(targets),
        outside_polytope=int(len(targets) - len(covered)),
    )


def agents_section(plan: Plan) -> list[PlanAgent]:
    """One entry per agent: role, layer, in-neighbours (ascending), desired position and weights;
    a follower's zone (targets counted and on its boundary, its state and why it was
    regenerated) and its placement (``clear``, or ``pushed`` / ``blocked`` with Algorithm 1's own
    point and the agent ranked before it that it kept clear of)."""
    net = plan.network
    partial = {int(r): reason for r, reason in _partial_reasons(plan)}
    out = []
    for agent in range(1, net.n_agents + 1):
        role = net.role(agent)
        entry = PlanAgent(
            id=agent,
            role=role,
            layer=int(net.layer[agent]) if role == ROLE_FOLLOWER else 0,
            in_neighbours=sorted(net.neighbours_of(agent)),
            desired_position=_vec(plan.position(agent)),
            desired_weights={},
        )
        if role == ROLE_FOLLOWER:
            row = agent - net.first_follower
            weights = plan.weights_of(agent)
            entry.desired_weights = {str(j): round(weights[j], 12) for j in sorted(weights)}
            entry.zone_target_count = int(plan.zone_counts[row])
            entry.zone_boundary_count = (
                int(plan.boundary_counts[row]) if plan.boundary_counts is not None else 0
            )
            entry.zone_state = str(plan.zone_state[row])
            if plan.zone_shares is not None:
                entry.zone_share = _round(float(plan.zone_shares[row]))
            if plan.zone_state[row] == "regenerated":
                entry.zone_reason = plan.regeneration_reason(row)
            elif row in partial:
                entry.zone_reason = partial[row]
            code = int(plan.placement[row]) if plan.placement is not None else placement.PLACED_CLEAR
            entry.placement = placement.PLACEMENT_NAMES[code]
            if code != placement.PLACED_CLEAR:
                own = plan.centroid_positions[row]
                entry.algorithm1_position = _vec(own)
                entry.placement_moved_m = _round(float(np.hypot(*(plan.position(agent)[:2] - own[:2]))))
                entry.clear_of = int(plan.nearest_agent[row])
                entry.clear_of_m = _round(float(plan.nearest_m[row]))
        out.append(entry)
    return out


def _partial_reasons(plan: Plan) -> list[tuple[int, str]]:
    """``(row, reason)`` for each zone that counts under one target's worth."""
    out = []
    for row in plan.partly_regenerated():
        share = float(plan.zone_shares[row])
        out.append(
            (
                int(row),
                f"under one target's worth counts ({share:.2f}, targets near its faces count in part): "
                f"its regeneration makes up {1.0 - share:.2f}",
            )
        )
    return out


def closest_pairs(positions_xy: np.ndarray, below_m: float) -> tuple[float, list[int], list[list[Any]]]:
    """The horizontal closest pair of ``(N, 2)`` points (distance, 1-based ids) and every pair
    closer than ``below_m`` (``[a, b, distance]``, closest first)."""
    if len(positions_xy) < 2:
        return float("inf"), [], []
    from scipy.spatial import cKDTree  # here: the live commands start without scipy

    tree = cKDTree(positions_xy)
    pairs = tree.query_pairs(max(below_m, 1e-9), output_type="ndarray")
    d, idx = tree.query(positions_xy, k=2)
    i = int(np.argmin(d[:, 1]))
    # a point's own index may come second among duplicates
    other = int(idx[i, 1]) if idx[i, 1] != i else int(idx[i, 0])
    closest = [i + 1, other + 1]
    below = []
    if len(pairs):
        dist = np.hypot(*(positions_xy[pairs[:, 0]] - positions_xy[pairs[:, 1]]).T)
        for k in np.argsort(dist):
            below.append([int(pairs[k, 0]) + 1, int(pairs[k, 1]) + 1, _round(float(dist[k]))])
    return float(d[i, 1]), sorted(closest), below


def plan_section(
    plan: Plan, targets: Targets, elapsed_s: float, algorithm1: Plan | None = None
) -> PlanSection:
    """The plan's summary: its zones, its separation and its cost, beside Algorithm 1's own
    plan (the same without any placement) when given."""
    net = plan.network
    dim = net.dim
    state = plan.zone_state
    ids = net.follower_ids
    pts = planar(targets.positions, dim)
    clear = plan.clearance
    codes = plan.placement if plan.placement is not None else np.zeros(len(ids), dtype=np.int8)
    below_m = clear.clear_m if clear is not None else 0.0
    closest_m, pair, below = closest_pairs(plan.desired_positions[:, :2], below_m - 1e-9)
    sep = PlanSeparation(
        clear_m=None if clear is None else clear.clear_m,
        reach_m=None if clear is None else clear.reach_m,
        min_pair_m=_round(closest_m),
        min_pair=pair,
        pairs_below_clear=below,
        pushed=[int(i) for i in ids[codes == placement.PLACED_PUSHED]],
        # pushed farther than the sensor can confirm at rest: the flight may place it elsewhere
        unconfirmed=[
            int(ids[r])
            for r in np.flatnonzero(codes == placement.PLACED_PUSHED)
            if clear is not None
            and not clear.confirmed(
                float(np.hypot(*(plan.desired_positions[ids[r] - 1, :2] - plan.centroid_positions[r, :2])))
            )
        ],
        blocked=[int(i) for i in ids[codes == placement.PLACED_BLOCKED]],
        guaranteed=clear is not None and not below,
    )
    doc = PlanSection(
        normalization=plan.normalization,
        time_ms=round(elapsed_s * 1e3, 3),
        min_desired_weight=_round(plan.min_desired_weight),
        regenerated_zones=[int(i) for i in ids[state == "regenerated"]],
        regenerated=[
            Regenerated(agent=int(ids[r]), reason=plan.regeneration_reason(r))
            for r in np.flatnonzero(state == "regenerated")
        ],
        partly_regenerated=[
            PartlyRegenerated(agent=int(ids[r]), share=_round(float(plan.zone_shares[r])), reason=reason)
            for r, reason in _partial_reasons(plan)
        ],
        degenerate_zones=[int(i) for i in ids[state == "degenerate"]],
        locational_cost=_round(
            metrics.locational_cost(plan.desired_positions[:, :dim], pts, targets.intensity)
        ),
        separation=sep,
    )
    if algorithm1 is not None:
        a1_m, a1_pair, a1_below = closest_pairs(algorithm1.desired_positions[:, :2], below_m - 1e-9)
        doc.algorithm1 = Algorithm1Summary(
            min_pair_m=_round(a1_m),
            min_pair=a1_pair,
            pairs_below_clear=len(a1_below),
            separation_feasible=not a1_below,
            locational_cost=_round(
                metrics.locational_cost(algorithm1.desired_positions[:, :dim], pts, targets.intensity)
            ),
            max_moved_m=_round(
                float(
                    np.hypot(*(plan.desired_positions[:, :2] - algorithm1.desired_positions[:, :2]).T).max()
                )
            ),
        )
    return doc


def plan_document(
    fleet: Fleet, plan: Plan, targets: Targets, elapsed_s: float, algorithm1: Plan | None = None
) -> PlanDocument:
    """The whole ``gcs plan`` document."""
    return PlanDocument(
        format=PLAN_FORMAT,
        fleet=fleet.name,
        fleet_file=str(fleet.path),
        mission=mission_section(fleet),
        targets=targets_section(fleet, targets, plan),
        plan=plan_section(plan, targets, elapsed_s, algorithm1),
        agents=agents_section(plan),
    )


def plan_notes(
    plan: PlanSection, agents: Sequence[PlanAgent], mission: MissionSection | None = None
) -> list[str]:
    """What ``gcs plan`` and ``gcs simulate`` say of a plan beyond its summary line: the
    followers moved clear of others, and plainly, where the separation cannot be kept (and,
    given the mission, the braking its separation counts on)."""
    sep = plan.separation
    by_id = {a.id: a for a in agents}
    notes = []
    kept = None if mission is None else mission.separation
    if sep.clear_m is None and kept is None:
        notes.append("the mission keeps no separation: the plan is Algorithm 1's own")
    elif sep.clear_m is None:
        notes.append(
            "the plan is Algorithm 1's own: followers are placed clear of each other on 2-D missions "
            "only; in flight the separation keeps apart the vehicles at one level"
        )
    if kept is not None:
        notes.append(
            f"the separation counts on every vehicle braking at {kept.brake_m_s2:g} m/s² or harder "
            f"(ArduCopter: {BRAKING_PARAM} >= {100 * kept.brake_m_s2:g} cm/s²); gcs up and gcs run "
            "read it from every vehicle and warn of any that brake softer"
        )
    if sep.pushed:
        moved = sorted(sep.pushed, key=lambda i: -by_id[i].placement_moved_m)
        worst = by_id[moved[0]]
        notes.append(
            f"{len(moved)} follower(s) placed {sep.clear_m:g} m clear of agents ranked before them "
            f"(Algorithm 1 put them closer); the largest move {worst.placement_moved_m:.2f} m "
            f"(agent {worst.id}, clear of agent {worst.clear_of})"
        )
    for agent in sep.blocked:
        a = by_id[agent]
        notes.append(
            f"WARNING: agent {agent}'s zone has no point {sep.clear_m:g} m clear of the agents ranked before it: "
            f"it is planned {a.clear_of_m:.2f} m from agent {a.clear_of}; the separation keeps them apart, "
            "so the fleet cannot settle at this plan"
        )
    for agent in sep.unconfirmed:
        a = by_id[agent]
        notes.append(
            f"WARNING: agent {agent} is placed {a.placement_moved_m:.2f} m from its zone's centroid, farther "
            "than its proximity sensor can confirm at rest: the fleet may not settle exactly at this plan"
        )
    if sep.pairs_below_clear and not sep.blocked and sep.clear_m is not None:
        a, b, d = sep.pairs_below_clear[0]
        notes.append(
            f"WARNING: {len(sep.pairs_below_clear)} pair(s) of desired positions under {sep.clear_m:g} m "
            f"(closest: agents {a} and {b}, {d:.2f} m)"
        )
    if plan.regenerated:
        by_reason: dict[str, list[int]] = {}
        for entry in plan.regenerated:
            by_reason.setdefault(entry.reason.split(" (")[0], []).append(entry.agent)
        parts = [
            f"{reason}: agents {', '.join(str(a) for a in ids)}" for reason, ids in sorted(by_reason.items())
        ]
        notes.append(f"{len(plan.regenerated)} zone(s) regenerated ({'; '.join(parts)})")
    if plan.partly_regenerated:
        who = ", ".join(str(e.agent) for e in plan.partly_regenerated)
        notes.append(
            f"{len(plan.partly_regenerated)} zone(s) count under one target's worth and take the rest "
            f"from their regeneration: agents {who}"
        )
    return notes


def separation_fields(t_s: np.ndarray, positions: np.ndarray, digits: int = 9) -> dict[str, Any]:
    """A flight's closest approaches, under the keys every flight document uses.

    ``min_separation_m`` (with ``min_horizontal_separation_m``, the same figure) is what the
    separation keeps: the horizontal distance between agents at one level
    (:data:`covernet.metrics.LEVEL_BAND_M`); ``min_separation_3d_m`` is the 3-D distance; when and
    between whom are :class:`fleet.documents.Approach` Structs.

    Args:
        t_s: ``(T,)`` seconds from coverage start; positions: ``(T, N, 3)`` map frame, metres.
    """
    level = metrics.min_separation(t_s, positions, horizontal=True)
    full = metrics.min_separation(t_s, positions)
    return {
        "min_separation_m": _round(level.distance_m, digits),
        "min_separation": Approach(t_s=_round(level.t_s, 6), agents=[level.agent_a, level.agent_b]),
        "min_horizontal_separation_m": _round(level.distance_m, digits),
        "min_separation_3d_m": _round(full.distance_m, digits),
        "min_separation_3d": Approach(t_s=_round(full.t_s, 6), agents=[full.agent_a, full.agent_b]),
    }


def flight_section(plan: Plan, flight: Flight, targets: Targets, rate_hz: float) -> FlightMetrics:
    """The metrics of a dry run, against the plan.

    ``lloyd_locational_cost`` is the centralized baseline: discrete Lloyd on the same targets,
    started from the plan's desired positions and run to convergence.
    """
    net = plan.network
    dim = net.dim
    t = flight.t_s
    err = metrics.max_error(flight.positions, plan.desired_positions)
    pts = planar(targets.positions, dim)
    final = flight.positions[-1]
    _, lloyd_cost, lloyd_iters = metrics.lloyd(pts, targets.intensity, plan.desired_positions[:, :dim])
    dt = 1.0 / rate_hz
    vel = np.diff(flight.positions, axis=0) / dt
    acc = np.diff(flight.positions, n=2, axis=0) / dt**2
    w_final = flight.weights[-1]
    return FlightMetrics(
        duration_s=_round(float(t[-1]), 6),
        rate_hz=rate_hz,
        converged_0p5_s=_round(metrics.settle_time(t, err, 0.5), 6),
        converged_0p1_s=_round(metrics.settle_time(t, err, 0.1), 6),
        final_max_error_m=_round(float(err[-1])),
        unsettled=[
            Unsettled(
                agent=u.agent,
                to_plan_m=_round(u.error_m),
                closing_m_s=_round(u.closing_m_s),
                stalled=u.stalled,
            )
            for u in metrics.unsettled(t, flight.positions, plan.desired_positions)
        ],
        **separation_fields(t, flight.positions),
        locational_cost=_round(metrics.locational_cost(final[:, :dim], pts, targets.intensity)),
        plan_locational_cost=_round(
            metrics.locational_cost(plan.desired_positions[:, :dim], pts, targets.intensity)
        ),
        lloyd_locational_cost=_round(lloyd_cost),
        lloyd_iterations=lloyd_iters,
        max_speed_m_s=_round(float(np.linalg.norm(vel, axis=-1).max()) if len(vel) else 0.0, 6),
        max_accel_m_s2=_round(float(np.linalg.norm(acc, axis=-1).max()) if len(acc) else 0.0, 6),
        weights=FlightWeights(
            final_min=_round(float(w_final.min())),
            final_max_sum_error=_round(float(np.abs(w_final.sum(axis=1) - 1.0).max())),
            all_positive=bool((flight.weights > 0).all()),
            final_max_error_to_desired=_round(
                float(metrics.weight_error(flight.weights[-1:], plan.desired_weights).max())
            ),
        ),
        wall_s=_round(flight.wall_s, 6),
        real_time_factor=_round(float(t[-1]) / flight.wall_s if flight.wall_s > 0 else None, 3),
    )


def flight_agents(plan: Plan, flight: Flight, agents: Sequence[PlanAgent]) -> list[FlownAgent]:
    """Each entry of :func:`agents_section` with its agent's flown result."""
    net = plan.network
    t = flight.t_s
    err = np.linalg.norm(flight.positions - plan.desired_positions[None], axis=-1)  # (T, N)
    werr = metrics.weight_error(flight.weights, plan.desired_weights)  # (T, N_F)
    out = []
    for entry in agents:
        agent = entry.id
        flown = FlownAgent(
            **msgspec.structs.asdict(entry),
            final_position=_vec(flight.positions[-1, agent - 1]),
            final_error_m=_round(float(err[-1, agent - 1])),
            converged_0p1_s=_round(metrics.settle_time(t, err[:, agent - 1], 0.1), 6),
        )
        if entry.role == ROLE_FOLLOWER:
            row = agent - net.first_follower
            nbrs = net.in_neighbours[row]
            flown.final_weights = {
                str(j): round(float(w), 12)
                for j, w in sorted(zip(nbrs, flight.weights[-1, row], strict=True))
            }
            flown.final_weight_error = _round(float(werr[-1, row]))
            flown.weights_converged_s = _round(metrics.settle_time(t, werr[:, row], WEIGHT_TOLERANCE), 6)
        out.append(flown)
    return out


def simulate_document(
    fleet: Fleet,
    plan: Plan,
    targets: Targets,
    plan_elapsed_s: float,
    flight: Flight,
    rate_hz: float,
    algorithm1: Plan | None = None,
    *,
    vehicle_model: str,
) -> SimulateDocument:
    """The whole ``gcs simulate`` document (``vehicle_model``: the vehicles the dry run flew)."""
    doc = plan_document(fleet, plan, targets, plan_elapsed_s, algorithm1)
    return SimulateDocument(
        format=SIMULATE_FORMAT,
        fleet=doc.fleet,
        fleet_file=doc.fleet_file,
        mission=doc.mission,
        targets=doc.targets,
        plan=doc.plan,
        agents=flight_agents(plan, flight, doc.agents),
        flight=flight_section(plan, flight, targets, rate_hz),
        vehicle_model=vehicle_model,
    )


def encode_json(doc: Any) -> bytes:
    """A document (a Struct of :mod:`fleet.documents`, or plain dicts and lists) as its file
    holds it: ``msgspec.json``, indented by one space, keys in order, one newline at the end
    (UTF-8; NaN and inf as null)."""
    return msgspec.json.format(ENCODER.encode(doc), indent=1) + b"\n"


def write_json(doc: Any, path: str | Path) -> None:
    """Write a document (:func:`encode_json`) atomically: a reader never sees half a file."""
    write_atomic(path, encode_json(doc))
