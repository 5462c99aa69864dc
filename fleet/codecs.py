"""Message codecs for Zenoh payloads, every one importable from here.

Small messages are JSON objects (readable by any client), each defined once as a ``msgspec``
Struct: it validates types and bounds as it decodes, and generates the JSON schema the flight
log carries (:func:`fleet.schemas.json_schema`). Target lists, which can hold many thousands of
points, are a little binary block. Every decoder raises :class:`CodecError` on anything invalid, naming the
field: a hostile or malformed payload never reaches the callers as a wrong value.

The messages are defined here (agent state, coverage), in :mod:`fleet.missioncodec` (the
mission) and in :mod:`fleet.sensorcodecs` (the sensors' queries, answers and readings), on the
shared types of :mod:`fleet.codecbase`; every name stays importable from here.
"""

from __future__ import annotations

from typing import Annotated

import msgspec

# the `X as X` imports are re-exports: callers import these names from fleet.codecs
from fleet.codecbase import ENCODER as ENCODER
from fleet.codecbase import MAX_COORD_M as MAX_COORD_M
from fleet.codecbase import MAX_PAYLOAD as MAX_PAYLOAD
from fleet.codecbase import AgentId as AgentId
from fleet.codecbase import CodecError as CodecError
from fleet.codecbase import Coord as Coord
from fleet.codecbase import Count as Count
from fleet.codecbase import SimTime as SimTime
from fleet.codecbase import Vec3 as Vec3
from fleet.codecbase import check_id, decode_struct
from fleet.missioncodec import CENTROID_FORMS as CENTROID_FORMS
from fleet.missioncodec import GCS_LOSS_POLICIES as GCS_LOSS_POLICIES
from fleet.missioncodec import MISSION_FORMAT as MISSION_FORMAT
from fleet.missioncodec import PHASES as PHASES
from fleet.missioncodec import SETPOINT_RATE_HZ_RANGE as SETPOINT_RATE_HZ_RANGE
from fleet.missioncodec import STALE_AFTER_S_RANGE as STALE_AFTER_S_RANGE
from fleet.missioncodec import TIME_SCALE_RANGE as TIME_SCALE_RANGE
from fleet.missioncodec import AgentSpec as AgentSpec
from fleet.missioncodec import Mission as Mission
from fleet.missioncodec import MissionWire as MissionWire
from fleet.sensorcodecs import MAX_NEARBY as MAX_NEARBY
from fleet.sensorcodecs import MAX_QUERY_BYTES as MAX_QUERY_BYTES
from fleet.sensorcodecs import TARGETS_MAGIC as TARGETS_MAGIC
from fleet.sensorcodecs import TARGETS_VERSION as TARGETS_VERSION
from fleet.sensorcodecs import Nearby as Nearby
from fleet.sensorcodecs import ZoneQuery as ZoneQuery
from fleet.sensorcodecs import ZoneTargets as ZoneTargets
from fleet.states import BridgeStatus, ZoneState


class AgentState(msgspec.Struct, frozen=True):
    """An agent's state (``agent/<id>/state``): position and velocity in the map frame.

    Attributes:
        agent_id: the agent.
        version: the mission version the bridge runs.
        sim_time_s: the vehicle's clock (``time_boot_ms``) when the position was measured.
        wall_time_s: the bridge's wall clock (Unix seconds) when it published.
        pos_m, vel_m_s: map frame.
        status: the bridge's state.
        rejected: inputs the bridge has refused so far (malformed or hostile Zenoh payloads
            of its process, bad MAVLink datagrams on its vehicle link).
    """

    agent_id: AgentId = msgspec.field(name="id")
    version: Annotated[int, msgspec.Meta(ge=0, lt=2**53)] = msgspec.field(name="v")
    sim_time_s: SimTime = msgspec.field(name="t")
    wall_time_s: Annotated[float, msgspec.Meta(ge=-1e11, le=1e11)] = msgspec.field(name="wall")
    pos_m: Vec3 = msgspec.field(name="pos")
    vel_m_s: Vec3 = msgspec.field(name="vel")
    status: BridgeStatus
    rejected: Count = msgspec.field(default=0, name="rej")

    def encode(self) -> bytes:
        return ENCODER.encode(self)

    @staticmethod
    def decode(payload: bytes, expected_id: int | None = None) -> AgentState:
        """The state in ``payload``; with ``expected_id`` (the id in the key it came on), one
        that names another agent is refused: a bridge may speak only for itself."""
        state = decode_struct(_AGENT_STATE, payload)
        check_id(state.agent_id, expected_id)
        return state


class Coverage(msgspec.Struct, frozen=True):
    """A follower's (or leader's) coverage report (``agent/<id>/coverage``).

    Attributes:
        agent_id: the agent.
        sim_time_s: its vehicle clock at the decision.
        weights: in-neighbour id -> weight (empty for leaders).
        zone_count: targets seen inside the zone.
        zone_state: the zone's state (``leader`` for a leader).
        setpoint_m: the setpoint sent, map frame.
        status: the bridge's state (as in :class:`AgentState`).
        latency_ms: from the newest neighbour state used to the setpoint sent (wall clock).
        setpoints_sent: setpoints the bridge has sent its vehicle so far (a reader of these
            reports, sent only every few ticks, gets the setpoint rate from it).
    """

    agent_id: AgentId = msgspec.field(name="id")
    sim_time_s: SimTime = msgspec.field(name="t")
    weights: Annotated[dict[AgentId, Coord], msgspec.Meta(max_length=8)]
    zone_count: Count
    zone_state: ZoneState
    setpoint_m: Vec3 = msgspec.field(name="setpoint")
    status: BridgeStatus
    latency_ms: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)] = 0.0
    setpoints_sent: Count = msgspec.field(default=0, name="sent")

    def encode(self) -> bytes:
        return ENCODER.encode(self)

    @staticmethod
    def decode(payload: bytes, expected_id: int | None = None) -> Coverage:
        """The report in ``payload``; with ``expected_id``, one that names another agent is
        refused."""
        report = decode_struct(_COVERAGE, payload)
        check_id(report.agent_id, expected_id)
        return report


_AGENT_STATE = msgspec.json.Decoder(AgentState)
_COVERAGE = msgspec.json.Decoder(Coverage)
