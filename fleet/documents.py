"""The JSON documents of ``gcs plan`` (``covernet.plan/1``) and ``gcs simulate``
(``covernet.simulate/1``), each defined once as a ``msgspec`` Struct: :mod:`gcs.report` builds
them, :func:`gcs.report.write_json` writes them, their JSON schemas are generated from these
definitions (:func:`fleet.documentschemas.document_schema`), and ``msgspec.json.decode(data,
type=SimulateDocument)`` reads one back, checked.

The sections are shared: ``gcs up``'s summary and ``gcs log summary`` (:mod:`fleet.flightdocuments`)
report their mission, plan and agents in these same shapes. Keys are written in the order the
fields are declared; a field whose default is ``UNSET`` is a key that only some entries have (a
follower's zone, a pushed follower's move), absent from the others, while ``None`` is written
as ``null``. Distances are metres in the map frame (x east, y north, z up), times seconds.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Annotated, Literal

import msgspec
from msgspec import UNSET, UnsetType

from covernet.separation import SeparationParams
from fleet.states import ZoneState

__all__ = [
    "PLAN_FORMAT",
    "SIMULATE_FORMAT",
    "Algorithm1Summary",
    "Approach",
    "FlightMetrics",
    "FlightWeights",
    "FlownAgent",
    "Gains",
    "MissionSection",
    "PartlyRegenerated",
    "PlanAgent",
    "PlanDocument",
    "PlanSection",
    "PlanSeparation",
    "Regenerated",
    "SeparationSection",
    "SimulateDocument",
    "TargetsSection",
    "Unsettled",
]

PLAN_FORMAT = "covernet.plan/1"
SIMULATE_FORMAT = "covernet.simulate/1"

#: A rounded figure: ``null`` where it is not finite (never reached, not known, no pair).
Figure = float | None
Role = Literal["boundary", "core", "follower"]
Placement = Literal["clear", "pushed", "blocked"]
#: ``[a, b]``: two agent ids, ascending.
Pair = Annotated[list[int], msgspec.Meta(description="two agent ids, ascending")]


# ----------------------------------------------------------------------------------- mission

#: The mission's separation (``[mission.separation]``): every field of
#: :class:`covernet.separation.SeparationParams`, in its order.
SeparationSection = msgspec.defstruct(
    "SeparationSection",
    [(f.name, typing.get_type_hints(SeparationParams)[f.name]) for f in dataclasses.fields(SeparationParams)],
    kw_only=True,
    module=__name__,
)


class Gains(msgspec.Struct, kw_only=True):
    """The law's gains ``k1..k4`` by role."""

    leaders: list[float]
    followers: list[float]


class MissionSection(msgspec.Struct, kw_only=True):
    """What the mission is: geometry, network size and law (``boundary``: the leading polygon's
    vertices; ``core``: the core leader's point)."""

    dimension: Literal[2, 3]
    n_agents: int
    n_boundary: int
    n_followers: int
    layers: int
    boundary: list[list[float]]
    core: list[float]
    altitude_m: float
    epsilon: float
    centroid: Literal["weighted", "count"]
    setpoint_rate_hz: float
    gains: Gains
    separation: SeparationSection | None


class TargetsSection(msgspec.Struct, kw_only=True):
    """Where the targets came from and how many the network can see."""

    source: Annotated[str, msgspec.Meta(description="a built-in shape name or a CSV path")]
    count: int
    outside_polytope: Annotated[int, msgspec.Meta(description="targets no zone of the first layer holds")]


# -------------------------------------------------------------------------------------- plan


class Regenerated(msgspec.Struct, kw_only=True):
    """A zone regenerated wholly, and why."""

    agent: int
    reason: str


class PartlyRegenerated(msgspec.Struct, kw_only=True):
    """A zone that counts under one target's worth, its share and why."""

    agent: int
    share: Figure
    reason: str


class PlanSeparation(msgspec.Struct, kw_only=True):
    """The plan's separation: the closest pair of desired positions (horizontal), the pairs
    under ``clear_m``, and the followers the placement moved (``pushed``), could not clear
    (``blocked``) or pushed farther than the proximity sensor confirms at rest
    (``unconfirmed``). ``clear_m`` and ``reach_m`` are null when the mission keeps none."""

    clear_m: float | None
    reach_m: float | None
    min_pair_m: Figure
    min_pair: list[int]
    pairs_below_clear: Annotated[
        list[tuple[int, int, float]], msgspec.Meta(description="[a, b, distance_m], closest first")
    ]
    pushed: list[int]
    unconfirmed: list[int]
    blocked: list[int]
    guaranteed: bool


class Algorithm1Summary(msgspec.Struct, kw_only=True):
    """Algorithm 1's own plan (no placement), beside the plan flown."""

    min_pair_m: Figure
    min_pair: list[int]
    pairs_below_clear: Annotated[int, msgspec.Meta(description="how many pairs are under clear_m")]
    separation_feasible: bool
    locational_cost: Figure
    max_moved_m: Annotated[Figure, msgspec.Meta(description="the placement's largest move from it")]


class PlanSection(msgspec.Struct, kw_only=True):
    """The plan's summary: its zones, its separation and its cost."""

    normalization: Literal["weighted", "count"]
    time_ms: float
    min_desired_weight: Figure
    regenerated_zones: list[int]
    regenerated: list[Regenerated]
    partly_regenerated: list[PartlyRegenerated]
    degenerate_zones: list[int]
    locational_cost: Figure
    separation: PlanSeparation
    algorithm1: Algorithm1Summary | UnsetType = UNSET


class PlanAgent(msgspec.Struct, kw_only=True):
    """One agent of the plan: role, layer (0 for leaders), in-neighbours (ascending), desired
    position and weights (by in-neighbour id; none for a leader). The zone and placement keys
    are a follower's only; ``zone_reason`` says why a zone was regenerated (wholly or in part);
    a ``pushed`` or ``blocked`` follower has Algorithm 1's own point and the agent ranked
    before it that it keeps clear of."""

    id: int
    role: Role
    layer: int
    in_neighbours: list[int]
    desired_position: list[float]
    desired_weights: dict[str, float]
    zone_target_count: int | UnsetType = UNSET
    zone_boundary_count: int | UnsetType = UNSET
    zone_state: ZoneState | UnsetType = UNSET
    zone_share: Figure | UnsetType = UNSET
    zone_reason: str | UnsetType = UNSET
    placement: Placement | UnsetType = UNSET
    algorithm1_position: list[float] | UnsetType = UNSET
    placement_moved_m: Figure | UnsetType = UNSET
    clear_of: int | UnsetType = UNSET
    clear_of_m: Figure | UnsetType = UNSET


class PlanDocument(msgspec.Struct, kw_only=True):
    """``gcs plan --json``: the mission, its targets, its plan and every agent's."""

    format: Literal["covernet.plan/1"]
    fleet: str
    fleet_file: str
    mission: MissionSection
    targets: TargetsSection
    plan: PlanSection
    agents: list[PlanAgent]


# ------------------------------------------------------------------------------------ flight


class Unsettled(msgspec.Struct, kw_only=True):
    """An agent more than 0.1 m from its plan at the end, and how fast it closed on it over the
    last 5 s (``stalled``: slower than 0.05 m/s)."""

    agent: int
    to_plan_m: Figure
    closing_m_s: Figure
    stalled: bool


class Approach(msgspec.Struct, kw_only=True):
    """A closest approach: when (s from coverage start) and between whom. ``source`` (``gcs
    up`` only) says where the figure came from when it is the sitl's ground truth."""

    t_s: Figure
    agents: list[int]
    source: str | UnsetType = UNSET


class FlightWeights(msgspec.Struct, kw_only=True):
    """The followers' learned weights at the end of the flight."""

    final_min: Figure
    final_max_sum_error: Figure
    all_positive: bool
    final_max_error_to_desired: Figure


class FlightMetrics(msgspec.Struct, kw_only=True):
    """The metrics of a flight against its plan (``gcs simulate``'s ``flight``; ``gcs log
    summary``'s has the same keys). ``converged_*_s``: the time after which the largest error
    to the plan stays below 0.5 m or 0.1 m (null if it never does); ``min_separation_m``: the
    closest approach horizontally between agents at one level, ``min_separation_3d_m`` in 3-D;
    the locational costs are the flight's end, the plan's and discrete Lloyd's from the plan."""

    duration_s: Figure
    rate_hz: float
    converged_0p5_s: Figure
    converged_0p1_s: Figure
    final_max_error_m: Figure
    unsettled: list[Unsettled]
    min_separation_m: Figure
    min_separation: Approach
    min_horizontal_separation_m: Figure
    min_separation_3d_m: Figure
    min_separation_3d: Approach
    locational_cost: Figure
    plan_locational_cost: Figure
    lloyd_locational_cost: Figure
    lloyd_iterations: int
    max_speed_m_s: Figure
    max_accel_m_s2: Figure
    weights: FlightWeights
    wall_s: Figure
    real_time_factor: Figure


class FlownAgent(PlanAgent, kw_only=True):
    """One agent of the plan and how it flew: its final position, error to the plan and time to
    0.1 m; a follower's final weights (by in-neighbour id), their error to the desired ones and
    when they came within 0.01 of them."""

    final_position: list[float]
    final_error_m: Figure
    converged_0p1_s: Figure
    final_weights: dict[str, float] | UnsetType = UNSET
    final_weight_error: Figure | UnsetType = UNSET
    weights_converged_s: Figure | UnsetType = UNSET


class SimulateDocument(msgspec.Struct, kw_only=True):
    """``gcs simulate --json``: the plan's document, every agent's flight, the flight's metrics
    and the vehicles the dry run flew (``arducopter`` or ``paper``)."""

    format: Literal["covernet.simulate/1"]
    fleet: str
    fleet_file: str
    mission: MissionSection
    targets: TargetsSection
    plan: PlanSection
    agents: list[FlownAgent]
    flight: FlightMetrics
    vehicle_model: str
