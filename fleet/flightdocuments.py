"""The JSON documents of a flown flight, each defined once as a ``msgspec`` Struct: ``gcs up``'s
summary (``covernet.up/1``, :mod:`gcs.upsummary`) and ``gcs log summary --json``
(``covernet.logsummary/1``, :mod:`gcs.logsummary`), with the mission record a flight log
carries (:class:`LogMission`). They report the mission, plan and agents in the shapes of
:mod:`fleet.documents`; their JSON schemas are generated from these definitions
(:func:`fleet.documentschemas.document_schema`).
"""

from __future__ import annotations

from typing import Any, Literal

import msgspec
from msgspec import UNSET, UnsetType

from fleet.documents import (
    Approach,
    Figure,
    FlightMetrics,
    FlightWeights,
    FlownAgent,
    MissionSection,
    PlanAgent,
    PlanSection,
)
from fleet.processreports import SitlReport
from fleet.states import MissionPhase

__all__ = [
    "LOGSUMMARY_FORMAT",
    "UP_FORMAT",
    "BrakingReport",
    "BridgeTotals",
    "Corruption",
    "GcsEvent",
    "GridInfo",
    "GroundTruth",
    "LinkHealth",
    "LogAgent",
    "LogEvent",
    "LogFlight",
    "LogFlightWeights",
    "LogMission",
    "LogStats",
    "MissionChange",
    "ProcessReports",
    "ProcessUsage",
    "RecorderStats",
    "Resources",
    "SummaryDocument",
    "UpAgent",
    "UpDocument",
    "UpFlight",
]

UP_FORMAT = "covernet.up/1"
LOGSUMMARY_FORMAT = "covernet.logsummary/1"


class LogMission(MissionSection, kw_only=True):
    """The mission as a flight log records it (the ``mission`` of its ``covernet.fleet``
    metadata, compact JSON): :class:`fleet.documents.MissionSection` and what rebuilding the
    network and the regeneration takes."""

    faces: list[list[int]] | None
    regeneration_sigma_m: float
    regeneration_resolution: int


# ------------------------------------------------------------------------------------ gcs up


class BrakingReport(msgspec.Struct, kw_only=True):
    """Each vehicle's braking parameter against the mission's ``brake_m_s2``
    (:func:`gcs.braking.braking_report`): ``under`` by agent id, in m/s²; ``unknown``: no
    answer; ``ok`` only when every vehicle answered and none is under."""

    param: str
    brake_m_s2: float
    checked: int
    under: dict[int, float]
    unknown: list[int]
    ok: bool


class UpFlight(msgspec.Struct, kw_only=True):
    """The flight as the gcs saw it from coverage start (``{}`` before it):
    ``largest_view_gap_s`` the longest its view of the whole fleet was missing, ``settled_s``
    when its settle detector said converged. With the sitl's ground truth, ``min_separation*``
    are the sitl's (``min_separation.source`` says so) and ``min_separation_observed*`` the
    gcs's."""

    braking: BrakingReport | UnsetType | None = UNSET
    duration_s: float | UnsetType = UNSET
    largest_view_gap_s: float | UnsetType = UNSET
    converged_0p5_s: Figure | UnsetType = UNSET
    converged_0p1_s: Figure | UnsetType = UNSET
    settled_s: Figure | UnsetType = UNSET
    final_max_error_m: Figure | UnsetType = UNSET
    min_separation_m: Figure | UnsetType = UNSET
    min_separation: Approach | UnsetType = UNSET
    min_horizontal_separation_m: Figure | UnsetType = UNSET
    min_separation_3d_m: Figure | UnsetType = UNSET
    min_separation_3d: Approach | UnsetType = UNSET
    locational_cost: Figure | UnsetType = UNSET
    min_separation_observed_m: Figure | UnsetType = UNSET
    min_separation_observed: Approach | UnsetType = UNSET


class UpAgent(PlanAgent, kw_only=True):
    """One agent of the plan and where the gcs last saw its vehicle (null: never)."""

    final_position: list[float] | None


class GcsEvent(msgspec.Struct, kw_only=True):
    """A ground-station event: simulated seconds, wall clock (Unix s), kind, text."""

    t_s: float
    wall: float
    kind: str
    text: str


class BridgeTotals(msgspec.Struct, kw_only=True):
    """The bridges' ``--stats-json`` figures summed up: setpoint rates (Hz), misses (%),
    neighbour state to setpoint latency (ms, from publication) and reaction (ms, from
    arrival), counts."""

    reported: int
    setpoint_rate_hz_min: Figure
    setpoint_rate_hz_median: Figure
    setpoints: int
    due: int
    missed_pct: Figure
    latency_ms_p50: Figure
    latency_ms_p99: Figure
    reaction_ms_p50: Figure
    reaction_ms_p99: Figure
    decisions: int
    sensor_queries: int
    stale_holds: int
    separation_acts: int
    nearby_stale: int


class ProcessReports(msgspec.Struct, kw_only=True):
    """What the sitl (its own ``--stats-json`` file) and the bridges reported on exit; either is
    absent when nothing reported it."""

    sitl: SitlReport | UnsetType = UNSET
    bridges: BridgeTotals | UnsetType = UNSET


class ProcessUsage(msgspec.Struct, kw_only=True):
    """One kind of process: how many, their CPU seconds, the largest and the summed peak
    resident set (MB)."""

    processes: int
    cpu_s: float
    peak_rss_mb_max: float
    peak_rss_mb_total: float


class Resources(msgspec.Struct, kw_only=True):
    """The flight's CPU and memory (``coverage_cores``: all processes, from 5 s into
    coverage)."""

    by_kind: dict[str, ProcessUsage]
    total_cpu_s: float
    wall_s: float
    mean_cores: Figure
    coverage_cores: Figure


class RecorderStats(msgspec.Struct, kw_only=True):
    """What the flight recorder wrote by the end of the flight (``--record``)."""

    path: str
    messages: int
    bytes: int
    dropped: int
    channels: int
    timer_flushes: int
    closed: bool


class UpDocument(msgspec.Struct, kw_only=True):
    """``gcs up --json``: the flight's summary, in the shape of ``gcs simulate``'s file."""

    format: Literal["covernet.up/1"]
    fleet: str
    fleet_file: str
    outcome: str
    mission: MissionSection
    plan: PlanSection
    agents: list[UpAgent]
    flight: UpFlight
    events: list[GcsEvent]
    processes: ProcessReports
    resources: Resources
    recorder: RecorderStats | UnsetType = UNSET


# --------------------------------------------------------------------------- gcs log summary


class Corruption(msgspec.Struct, kw_only=True):
    """Damage in the middle of the log, and where reading went on (null: nowhere after)."""

    at_byte: int
    resumed_at_byte: int | None
    reason: str


class LogStats(msgspec.Struct, kw_only=True):
    """The file: its size, messages, channels, log time span (s) and messages per topic
    (``/location/*`` and ``/mavlink/<dir>/*`` counted as one)."""

    bytes: int
    messages: int
    channels: int
    undecodable_messages: int
    start_s: Figure
    end_s: Figure
    duration_s: Figure
    topics: dict[str, int]


class MissionChange(msgspec.Struct, kw_only=True):
    """A mission the log recorded: when, its version and phase."""

    t_s: Figure
    version: int
    phase: MissionPhase


class GroundTruth(msgspec.Struct, kw_only=True):
    """Whether the log holds the plan and the world's targets."""

    plan: bool
    targets: bool


class GridInfo(msgspec.Struct, kw_only=True):
    """The time grid the agents' states were sampled on for the metrics."""

    rate_hz: Figure
    samples: int
    exact: bool
    agents_without_state: list[int]


class LogFlightWeights(FlightWeights, kw_only=True):
    """:class:`fleet.documents.FlightWeights` and the follower farthest from its desired
    weights."""

    final_max_error_agent: int | UnsetType = UNSET


#: ``gcs log summary``'s ``flight``: the keys of ``gcs simulate``'s
#: (:class:`fleet.documents.FlightMetrics`, generated from it), each present only when the log
#: has what it takes (none without agent states; only the times, errors and separation without
#: a plan or the targets), and the agent farthest from the plan.
LogFlight = msgspec.defstruct(
    "LogFlight",
    [
        (f.name, (LogFlightWeights if f.name == "weights" else f.type) | UnsetType, UNSET)
        for f in msgspec.structs.fields(FlightMetrics)
    ]
    + [("final_max_error_agent", int | UnsetType, UNSET)],
    kw_only=True,
    module=__name__,
    namespace={"__doc__": "A recorded flight's metrics against the plan recorded in its log."},
)


class LinkHealth(msgspec.Struct, kw_only=True):
    """One vehicle's rates from coverage start (Hz) and link health: where its setpoint rate
    came from (the MAVLink setpoints, the bridge's count, or its coverage reports), its
    ``link-lost`` reports, its longest state gap and, with MAVLink in the log, the traffic,
    sequence gaps and silences."""

    state_rate_hz: Figure
    coverage_rate_hz: Figure
    setpoint_rate_hz: Figure
    setpoint_source: str | None
    link_lost_reports: int
    longest_state_gap_s: Figure | UnsetType = UNSET
    mavlink_rx: int | UnsetType = UNSET
    mavlink_tx: int | UnsetType = UNSET
    mavlink_rx_rate_hz: Figure | UnsetType = UNSET
    mavlink_seq_gaps: int | UnsetType = UNSET
    mavlink_seq_duplicates: int | UnsetType = UNSET
    mavlink_loss_fraction: Figure | UnsetType = UNSET
    mavlink_longest_silence_s: Figure | UnsetType = UNSET
    mavlink_last_rx_s: Figure | UnsetType = UNSET


class LogAgent(FlownAgent, kw_only=True):
    """One agent of a recorded flight: the plan's entry and its flight (when the log has the
    plan, and the targets; null for an agent without states), and its link."""

    desired_position: list[float] | UnsetType = UNSET
    desired_weights: dict[str, float] | UnsetType = UNSET
    final_position: list[float] | UnsetType | None = UNSET
    final_error_m: Figure | UnsetType = UNSET
    converged_0p1_s: Figure | UnsetType = UNSET
    final_weights: dict[str, float | None] | UnsetType = UNSET
    link: LinkHealth


class LogEvent(msgspec.Struct, kw_only=True):
    """An event of the log: log time (s), kind, text."""

    t_s: Figure
    kind: str
    text: str


class SummaryDocument(msgspec.Struct, kw_only=True):
    """``gcs log summary --json``: the file, the mission it records (its ``covernet.fleet``
    metadata's, as recorded: :class:`LogMission`), coverage start (log time, s) and where it
    came from, the missions, the flight against the recorded plan, every agent's and the
    events."""

    format: Literal["covernet.logsummary/1"]
    file: str
    complete: bool
    warning: str | None
    corruptions: list[Corruption]
    fleet: str | None
    fleet_file: str | None
    source: str | None
    mission: dict[str, Any]
    log: LogStats
    coverage_start_s: Figure
    coverage_start_from: Literal["event", "mission", "log-start"]
    missions: list[MissionChange]
    ground_truth: GroundTruth
    grid: GridInfo | UnsetType = UNSET
    flight: LogFlight
    agents: list[LogAgent]
    events: list[LogEvent]
