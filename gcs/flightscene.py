"""The 3-D scenes of a flight log (``foxglove.SceneUpdate`` JSON): the leading polytope of a
mission, the plan's ground truth (desired positions, zones, targets), and the fleet in flight.

Pure functions of their inputs; :class:`gcs.recorder.FlightRecorder` decides when to write them.
Positions are map frame, metres; times integer nanoseconds of log time.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from covernet.network import ROLE_FOLLOWER
from covernet.planning import Plan
from covernet.targets import Targets
from fleet.codecs import Mission
from gcs import foxglove as fx

#: Targets drawn in the scene at most (the ground-truth channel keeps them all).
MAX_SCENE_TARGETS = 2000


def simplex_edges(simplices: np.ndarray) -> np.ndarray:
    """``(E, 2)`` vertex pairs of the edges of ``(S, k)`` simplices (0-based rows)."""
    simplices = np.asarray(simplices, dtype=np.int64)
    if simplices.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = list(combinations(range(simplices.shape[1]), 2))
    return np.concatenate([simplices[:, [a, b]] for a, b in pairs])


def mission_scene(t_ns: int, mission: Mission, faces: np.ndarray) -> bytes:
    """The leading polytope of ``mission``: the leaders' targets as cubes, outlined (a loop in
    2-D; in 3-D the edges of ``faces``, the network's ``(F, 3)`` 1-based boundary triangles)."""
    leaders = sorted(
        (a for a in mission.agents.values() if a.role == "boundary" and a.target is not None),
        key=lambda a: a.agent_id,
    )
    targets = [a.target for a in leaders]
    core = [a.target for a in mission.agents.values() if a.role == "core" and a.target is not None]
    if mission.dim == 2 or len(faces) == 0:
        outline = fx.lines(fx.LINE_LOOP, targets, fx.BOUNDARY_COLOR) if targets else None
    else:
        idx = simplex_edges(faces - 1)
        outline = fx.lines(fx.LINE_LIST, targets, fx.BOUNDARY_COLOR, indices=idx.ravel())
    cubes = [fx.cube(p, 1.6, (*fx.ROLE_COLORS["boundary"][:3], 0.35)) for p in targets]
    cubes += [fx.cube(p, 1.6, (*fx.ROLE_COLORS["core"][:3], 0.35)) for p in core]
    ent = fx.entity(
        t_ns,
        "leading_polytope",
        cubes=cubes,
        line_list=[outline] if outline else [],
        metadata={"mission_version": str(mission.version), "phase": mission.phase},
    )
    return fx.dumps(fx.scene_update([ent]))


def ground_truth_scene(t_ns: int, plan: Plan, targets: Targets) -> bytes:
    """The plan's desired positions and zones, and the world's targets (at most
    :data:`MAX_SCENE_TARGETS`, evenly picked), all marked as not known to the agents."""
    desired = plan.desired_positions
    zones = fx.lines(
        fx.LINE_LIST,
        desired,
        fx.DESIRED_ZONE_COLOR,
        1.0,
        simplex_edges(plan.network.in_neighbours - 1).ravel(),
    )
    plan_ent = fx.entity(
        t_ns,
        "plan",
        spheres=[fx.sphere(p, 0.8, fx.DESIRED_COLOR) for p in desired],
        line_list=[zones],
        metadata={"known_to_agents": "false", "what": "Algorithm 1 desired positions and zones"},
    )
    n = len(targets)
    pick = np.arange(n) if n <= MAX_SCENE_TARGETS else np.linspace(0, n - 1, MAX_SCENE_TARGETS).astype(int)
    spheres = [
        fx.sphere(targets.positions[k], 0.5, (0.1, 0.3 + 0.6 * float(targets.intensity[k]), 0.1, 0.9))
        for k in pick
    ]
    target_ent = fx.entity(
        t_ns,
        "targets",
        spheres=spheres,
        metadata={"known_to_agents": "false", "shown": f"{len(pick)} of {n}", "source": targets.name},
    )
    return fx.dumps(fx.scene_update([plan_ent, target_ent]))


def fleet_scene(
    t_ns: int,
    pos: np.ndarray,
    ok: np.ndarray,
    sp: np.ndarray | None,
    role_of: np.ndarray,
    zone_edges: np.ndarray,
) -> bytes:
    """Vehicles (leaders as cubes, followers as spheres, by role colour), the segment from each
    vehicle to its setpoint, and the live zones (edges of every follower's in-neighbour
    simplex).

    Args:
        pos: ``(N, 3)`` the vehicles' positions.
        ok: ``(N,)`` bool, the rows of ``pos`` to draw (finite).
        sp: ``(N, 3)`` their setpoints, or None.
        role_of: ``(N_fleet,)`` every agent's role; a snapshot of another size draws every
            vehicle as a follower and no zone.
        zone_edges: ``(E, 2)`` 0-based vehicle pairs of the zones' edges.
    """
    rows = np.flatnonzero(ok)
    if len(pos) == len(role_of):
        roles = role_of[rows]
    else:  # a snapshot that does not match the fleet: draw every vehicle as a follower
        roles = np.full(len(rows), ROLE_FOLLOWER, dtype=object)
    cubes = [
        fx.primitives_json(pos[rows[roles == r]], 1.2, fx.ROLE_COLORS[r])[1:-1]
        for r in ("boundary", "core")
        if (roles == r).any()
    ]
    entities = [
        fx.entity_json(
            t_ns,
            "vehicles",
            spheres=fx.primitives_json(pos[rows[roles == ROLE_FOLLOWER]], 1.0, fx.ROLE_COLORS[ROLE_FOLLOWER]),
            cubes="[" + ",".join(cubes) + "]",
        )
    ]
    if sp is not None and len(sp) == len(pos):
        good = rows[np.isfinite(sp[rows]).all(axis=1)]
        pairs = np.empty((2 * len(good), 3))
        pairs[0::2], pairs[1::2] = pos[good], sp[good]
        line = fx.line_list_json(pairs, range(len(pairs)), fx.SETPOINT_COLOR, 2.0)
        entities.append(fx.entity_json(t_ns, "setpoints", lines=line))
    edges = zone_edges
    if len(edges) and len(pos) == len(role_of):
        keep = ok[edges].all(axis=1)
        remap = np.full(len(pos), -1)
        remap[rows] = np.arange(len(rows))
        line = fx.line_list_json(pos[rows], remap[edges[keep]].ravel(), fx.ZONE_COLOR)
        entities.append(fx.entity_json(t_ns, "zones", lines=line))
    return fx.scene_update_json(entities)
