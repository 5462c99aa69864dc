"""The documents a flight log carries about its flight, built from the fleet and the plan: the
``covernet.fleet`` metadata record (name, network, mission parameters
(:class:`fleet.flightdocuments.LogMission`), home) and the
``covernet.Plan`` and ``covernet.Targets`` ground-truth messages (:mod:`fleet.logmessages`).

:class:`gcs.recorder.FlightRecorder` writes them; :mod:`gcs.logmodel` reads them back.
"""

from __future__ import annotations

import json
import time
from typing import Any

import msgspec

from covernet.network import ROLE_FOLLOWER
from covernet.planning import Plan
from covernet.targets import Targets
from fleet.codecbase import ENCODER
from fleet.fleetfile import Fleet
from fleet.flightdocuments import LogMission
from fleet.logmessages import PlanAgent, PlanMessage, TargetRow, TargetsMessage
from gcs import report

LOG_FORMAT = "covernet.log/1"
FLEET_METADATA = "covernet.fleet"


def fleet_metadata(fleet: Fleet, source: str) -> dict[str, str]:
    """The ``covernet.fleet`` metadata record of a log of ``fleet`` written by ``source``
    (``"live"`` or ``"simulate"``): string pairs, the tables as compact JSON, the creation time
    in Unix seconds."""
    m = fleet.mission
    mission = LogMission(
        **msgspec.structs.asdict(report.mission_section(fleet)),
        faces=None if m.faces is None else m.faces.tolist(),
        regeneration_sigma_m=m.regeneration_sigma_m,
        regeneration_resolution=m.regeneration_resolution,
    )
    home = fleet.world.home
    return {
        "format": LOG_FORMAT,
        "source": source,
        "fleet": fleet.name,
        "fleet_file": fleet.path.name,
        "fleet_path": str(fleet.path),
        "created_unix_s": f"{time.time():.3f}",
        "mission": ENCODER.encode(mission).decode(),
        "network": json.dumps(network_table(fleet), separators=(",", ":")),
        "home": json.dumps(
            {
                "latitude_deg": home.latitude_deg,
                "longitude_deg": home.longitude_deg,
                "altitude_m": home.altitude_m,
            }
        ),
        "world": json.dumps(
            {"targets": fleet.world.targets, "count": fleet.world.count, "seed": fleet.world.seed}
        ),
    }


def network_table(fleet: Fleet) -> list[dict[str, Any]]:
    """Every agent's id, role, layer, in-neighbours (simplex order) and MAVLink system id."""
    net = fleet.network
    return [
        {
            "id": a,
            "role": net.role(a),
            "layer": int(net.layer[a]),
            "in_neighbours": list(net.neighbours_of(a)),
            "system_id": fleet.vehicle(a).system_id,
        }
        for a in range(1, net.n_agents + 1)
    ]


def plan_message(plan: Plan) -> PlanMessage:
    """The ``covernet.Plan`` message: desired positions and weights of every agent."""
    net = plan.network
    agents = []
    for a in range(1, net.n_agents + 1):
        role = net.role(a)
        weights: list[float] = []
        count = state = None
        if role == ROLE_FOLLOWER:
            row = a - net.first_follower
            weights = [float(w) for w in plan.desired_weights[row]]
            count, state = int(plan.zone_counts[row]), str(plan.zone_state[row])
        position = plan.position(a)
        agents.append(
            PlanAgent(
                a,
                role,
                int(net.layer[a]),
                [int(j) for j in net.neighbours_of(a)],
                (float(position[0]), float(position[1]), float(position[2])),
                weights,
                count,
                state,
            )
        )
    min_weight = float(plan.min_desired_weight) if len(plan.desired_weights) else 0.0
    return PlanMessage(False, plan.normalization, min_weight, agents)


def targets_document(targets: Targets) -> TargetsMessage:
    """The ``covernet.Targets`` message: every target of the world."""
    rows = [
        TargetRow(p[0], p[1], p[2], i)
        for p, i in zip(targets.positions.tolist(), targets.intensity.tolist(), strict=True)
    ]
    return TargetsMessage(False, targets.name, len(rows), rows)
