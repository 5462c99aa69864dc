"""What the sitl and the bridges write to their ``--stats-json`` file as they exit, and what
``gcs up`` reads back into its summary: one definition each, for both ends."""

from __future__ import annotations

import msgspec


class SitlReport(msgspec.Struct, kw_only=True):
    """The sitl's run: simulated and wall seconds, its pace, the closest approach it saw (sitl
    truth, horizontal at one level) and the counts of what it received, refused and dropped."""

    vehicles: int
    sim_time_s: float
    wall_s: float
    real_time_factor: float
    speedup: float
    overruns: int
    min_separation_m: float | None
    min_separation_t_s: float | None
    min_separation_agents: list[int] | None
    messages: int
    setpoints: int
    commands: int
    refused: int
    foreign: int
    impaired: int
    dropped: int
    sensor_answers: int
    sensor_rejected: int


class BridgeReport(msgspec.Struct, kw_only=True):
    """One bridge: setpoints sent and due, its decisions, queries and holds, and the latency
    (ms) from a neighbour's state to the setpoint it fed (its last 2,000 of each)."""

    id: int
    setpoints: int
    due: int
    active_wall_s: float
    decisions: int
    queries: int
    stale_events: int
    separation_acts: int
    nearby_stale: int
    mavlink_rejected: int
    latency_ms_p50: float | None
    latency_ms_p99: float | None
    latency_ms: list[float]
    reaction_ms: list[float]


class BridgeReportFile(msgspec.Struct, kw_only=True):
    """A bridge process: its bridges, the payloads it rejected, its late ticks (tick wall time
    in s, lateness in ms; the first 10,000)."""

    bridges: list[BridgeReport]
    rejected_payloads: int
    late_ticks: list[tuple[float, float]]


_SITL = msgspec.json.Decoder(SitlReport)
_BRIDGES = msgspec.json.Decoder(BridgeReportFile)


def encode(stats: SitlReport | BridgeReportFile) -> bytes:
    """The file's JSON."""
    return msgspec.json.encode(stats)


def decode_sitl(data: bytes) -> SitlReport:
    """A sitl's file; raises ``msgspec.MsgspecError`` on anything else."""
    return _SITL.decode(data)


def decode_bridges(data: bytes) -> BridgeReportFile:
    """A bridge process's file; raises ``msgspec.MsgspecError`` on anything else."""
    return _BRIDGES.decode(data)
