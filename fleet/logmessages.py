"""The flight log's own messages, beside the fleet's Zenoh payloads (:mod:`fleet.codecs`):
the ground truth (Algorithm 1's plan and the world's targets, which no agent is given) and the
ground station's events. Each is defined once, as a ``msgspec`` Struct; the log's JSON schemas
are generated from these definitions (:func:`fleet.schemas.json_schema`)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

import msgspec

from fleet.codecs import ENCODER, AgentId, Coord, Vec3

__all__ = [
    "Event",
    "MavlinkHeader",
    "MavlinkRecord",
    "PlanAgent",
    "PlanMessage",
    "TargetRow",
    "TargetsMessage",
    "TrackedAgent",
    "Tracking",
    "decode_event",
    "decode_mavlink_header",
    "decode_targets",
]

Role = Literal["boundary", "core", "follower"]


class Event(msgspec.Struct, frozen=True):
    """A ground-station event: a stage change, a failsafe, a stale agent, an operator command,
    ``coverage-start``."""

    kind: Annotated[
        str, msgspec.Meta(description="what happened: coverage-start, stage, phase, failsafe, stale, ...")
    ]
    text: Annotated[str, msgspec.Meta(description="one line for the operator")]

    def encode(self) -> bytes:
        return ENCODER.encode(self)


class PlanAgent(msgspec.Struct, frozen=True, omit_defaults=True):
    """One agent of the plan; the zone fields are a follower's only."""

    id: AgentId
    role: Role
    layer: Annotated[int, msgspec.Meta(ge=0)]
    in_neighbours: Annotated[list[AgentId], msgspec.Meta(description="simplex order")]
    desired_position: Annotated[Vec3, msgspec.Meta(description="map frame, metres")]
    desired_weights: Annotated[list[float], msgspec.Meta(description="in in_neighbours order")]
    zone_target_count: Annotated[int, msgspec.Meta(ge=0)] | None = None
    zone_state: str | None = None


class PlanMessage(msgspec.Struct, frozen=True):
    """GROUND TRUTH, not known to the agents: Algorithm 1's desired positions and weights,
    computed by the gcs from the world's targets. Flights are judged against it; no agent
    uses it."""

    known_to_agents: Literal[False]
    normalization: Literal["weighted", "count"]
    min_desired_weight: float
    agents: list[PlanAgent]

    def encode(self) -> bytes:
        return ENCODER.encode(self)


class TargetRow(msgspec.Struct, frozen=True):
    """One target, map frame (x east, y north, z up), metres."""

    x: Coord
    y: Coord
    z: Coord
    intensity: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)]


class TargetsMessage(msgspec.Struct, frozen=True):
    """GROUND TRUTH, not known to the agents: the world's targets (the sitl's world or the dry
    run's); each agent only ever sees those inside its zone through its sensor."""

    known_to_agents: Literal[False]
    source: Annotated[str, msgspec.Meta(description="a built-in shape name or a CSV path")]
    count: Annotated[int, msgspec.Meta(ge=1)]
    targets: list[TargetRow]

    def encode(self) -> bytes:
        return ENCODER.encode(self)


class TrackedAgent(msgspec.Struct, frozen=True):
    """One agent against its plan, for a plot: its distance to its planned position and a
    follower's weights beside the plan's (lists, so a plot path indexes them)."""

    id: AgentId
    error_m: Annotated[
        float | None, msgspec.Meta(description="distance to its planned position, metres; null: unknown")
    ]
    weights: Annotated[
        list[float],
        msgspec.Meta(description="a follower's last reported weights, in_neighbours order; [] else"),
    ]
    desired_weights: Annotated[
        list[float], msgspec.Meta(description="the plan's, same order; [] for a leader")
    ]


class Tracking(msgspec.Struct, frozen=True):
    """The fleet against its plan at one instant (``/fleet/tracking``, 10 Hz of log time): what
    a plot of every agent's error and of one follower's weights reads."""

    t: Annotated[float, msgspec.Meta(description="simulation clock, s")]
    max_error_m: Annotated[float | None, msgspec.Meta(description="the worst agent's error, metres")]
    agents: Annotated[list[TrackedAgent], msgspec.Meta(description="row i is agent i + 1")]

    def encode(self) -> bytes:
        return ENCODER.encode(self)


class MavlinkHeader(msgspec.Struct, frozen=True):
    """The link header of a recorded MAVLink message (``/mavlink/{rx,tx}/<TYPE>``)."""

    agent_id: Annotated[int, msgspec.Meta(ge=1, description="the vehicle's agent id")]
    system_id: Annotated[int, msgspec.Meta(ge=0, le=255)]
    component_id: Annotated[int, msgspec.Meta(ge=0, le=255)]
    seq: Annotated[int, msgspec.Meta(ge=0, le=255, description="the sender's sequence number")]


class MavlinkRecord(MavlinkHeader, frozen=True):
    """A recorded MAVLink message: the link header and pymavlink's ``msg.to_dict()`` fields
    (the channel's schema types them from pymavlink's definition of the message)."""

    fields: dict[str, Any]

    def encode(self) -> bytes:
        return ENCODER.encode(self)


_EVENT = msgspec.json.Decoder(Event)
_MAVLINK_HEADER = msgspec.json.Decoder(MavlinkHeader)
_TARGETS = msgspec.json.Decoder(TargetsMessage)


def decode_event(payload: bytes) -> Event:
    """An event message; raises ``msgspec.MsgspecError`` on anything else."""
    return _EVENT.decode(payload)


def decode_targets(payload: bytes) -> TargetsMessage:
    """A targets message; raises ``msgspec.MsgspecError`` on anything else."""
    return _TARGETS.decode(payload)


def decode_mavlink_header(payload: bytes) -> MavlinkHeader:
    """The link header of a recorded MAVLink message (its fields are skipped, not decoded);
    raises ``msgspec.MsgspecError`` on anything else."""
    return _MAVLINK_HEADER.decode(payload)
