"""The mission message (``covernet/<fleet>/mission``): what the gcs tells every bridge, and
the ranges of its rates and times (which the fleet file's are checked against too).

JSON: a :class:`MissionWire` Struct, its agents keyed by id and its policies left out at their
defaults; :class:`Mission` is the decoded, checked form the bridges use.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Annotated, Any, Literal

import msgspec

from covernet.separation import SeparationParams
from fleet.codecbase import ENCODER, AgentId, CodecError, Coord, Vec3, decode_struct
from fleet.states import MissionPhase

MISSION_FORMAT = "covernet.mission/1"
PHASES = tuple(MissionPhase)
#: The ranges (inclusive) of the mission's rates and times, in the fleet file and on the wire:
#: a bridge sleeps 1/rate between ticks and scales every wait by the time scale.
SETPOINT_RATE_HZ_RANGE = (1.0, 100.0)
TIME_SCALE_RANGE = (0.01, 100.0)
STALE_AFTER_S_RANGE = (0.01, 3600.0)
#: The range of every separation parameter (lengths, speeds, times), in the fleet file and on
#: the wire.
SEPARATION_RANGE = (-1000.0, 1000.0)
#: The zone centroid's forms (the fleet file's ``mission.centroid``).
CENTROID_FORMS = ("weighted", "count")
#: What bridges in coverage do when the ground station vanishes (the fleet file's
#: ``mission.on_gcs_loss``).
GCS_LOSS_POLICIES = ("continue", "hold")


@dataclass(frozen=True)
class AgentSpec:
    """What one agent's bridge is told: its role, its in-neighbours (followers) or its fixed
    target (leaders, map frame), and its vehicle's MAVLink system id."""

    agent_id: int
    role: str
    in_neighbours: tuple[int, ...] = ()
    target: tuple[float, float, float] | None = None
    system_id: int = 0


@dataclass(frozen=True)
class Mission:
    """The mission as the gcs publishes it to the fleet (``covernet/<fleet>/mission``).

    It carries the network and the leaders' targets, never a follower's desired position: no
    agent uses Algorithm 1. ``version`` changes with the geometry, ``phase`` with operations.

    Attributes:
        fleet: the fleet's name.
        version: increases with every new geometry.
        phase: ``standby`` (fly nothing), ``coverage`` (run the law), ``hold`` (hold the last
            setpoint), ``land`` / ``rtl`` (stop streaming; the gcs commands the vehicles).
        dim: 2 or 3.
        altitude_m: the mission altitude.
        epsilon: weight lower bound.
        setpoint_rate_hz: decisions and setpoints per simulated second.
        time_scale: simulated seconds per wall second (the sitl's speed factor; 1 for real).
        sensor_margin_m: how far zone queries widen the zone (a cache against re-querying).
        stale_after_s: a neighbour state older than this (simulated seconds) is stale.
        agents: every agent's spec, by id.
        on_gcs_loss: ``"continue"`` covering or ``"hold"`` position while no ground station is
            alive (one of GCS_LOSS_POLICIES).
        separation: how bridges keep their vehicles apart, from what the proximity sensor
            (``world/nearby/<id>``) reports; None: the paper's law as written.
        centroid: the zone centroid's form, ``"weighted"`` or ``"count"`` (the plan's).
    """

    fleet: str
    version: int
    phase: str
    dim: int
    altitude_m: float
    epsilon: float
    setpoint_rate_hz: float
    time_scale: float
    sensor_margin_m: float
    stale_after_s: float
    agents: dict[int, AgentSpec]
    separation: SeparationParams | None = None
    on_gcs_loss: str = "continue"
    centroid: str = "weighted"

    def encode(self) -> bytes:
        agents = {
            a.agent_id: _AgentWire(a.role, a.system_id, list(a.in_neighbours), a.target)
            for a in self.agents.values()
        }
        sep = None if self.separation is None else _SeparationWire(**asdict(self.separation))
        wire = MissionWire(
            format=MISSION_FORMAT,
            fleet=self.fleet,
            version=self.version,
            phase=self.phase,
            dim=self.dim,
            altitude_m=self.altitude_m,
            epsilon=self.epsilon,
            setpoint_rate_hz=self.setpoint_rate_hz,
            time_scale=self.time_scale,
            sensor_margin_m=self.sensor_margin_m,
            stale_after_s=self.stale_after_s,
            agents=agents,
            separation=sep,
            on_gcs_loss=None if self.on_gcs_loss == "continue" else self.on_gcs_loss,
            centroid=None if self.centroid == "weighted" else self.centroid,
        )
        return ENCODER.encode(wire)

    @staticmethod
    def decode(payload: bytes) -> Mission:
        wire: MissionWire = decode_struct(_MISSION, payload)
        agents: dict[int, AgentSpec] = {}
        for the_id, entry in wire.agents.items():
            if entry.role == "follower" and len(entry.in_neighbours) != wire.dim + 1:
                raise CodecError(f"agents.{the_id}: a follower has {wire.dim + 1} in-neighbours")
            if entry.role != "follower" and entry.target is None:
                raise CodecError(f"agents.{the_id}: a leader needs a target")
            agents[the_id] = AgentSpec(
                the_id, entry.role, tuple(entry.in_neighbours), entry.target, entry.system_id
            )
        for a in agents.values():
            for j in a.in_neighbours:
                if j not in agents:
                    raise CodecError(f"agents.{a.agent_id}: in-neighbour {j} is not in the mission")
        separation = None
        if wire.separation is not None:
            try:
                separation = SeparationParams(**msgspec.structs.asdict(wire.separation))
            except ValueError as exc:
                raise CodecError(str(exc)) from None
        return Mission(
            fleet=wire.fleet,
            version=wire.version,
            phase=wire.phase,
            dim=wire.dim,
            altitude_m=wire.altitude_m,
            epsilon=wire.epsilon,
            setpoint_rate_hz=wire.setpoint_rate_hz,
            time_scale=wire.time_scale,
            sensor_margin_m=wire.sensor_margin_m,
            stale_after_s=wire.stale_after_s,
            agents=agents,
            separation=separation,
            on_gcs_loss=wire.on_gcs_loss or "continue",
            centroid=wire.centroid or "weighted",
        )

    def with_phase(self, phase: str) -> Mission:
        if phase not in PHASES:
            raise ValueError(f"phase must be one of {PHASES}")
        return replace(self, phase=phase)


def _bounded(bounds: tuple[float, float]) -> Any:
    return Annotated[float, msgspec.Meta(ge=bounds[0], le=bounds[1])]


class _AgentWire(msgspec.Struct, frozen=True, omit_defaults=True):
    """One agent of a mission as it travels (its id is its key)."""

    role: Literal["boundary", "core", "follower"]
    system_id: Annotated[int, msgspec.Meta(ge=0, le=255)] = 0
    in_neighbours: list[AgentId] = []
    target: Vec3 | None = None


#: The separation as it travels: every field of SeparationParams, within 1000; a field a sender
#: does not know yet takes its default (a mission from an older gcs).
_SeparationWire = msgspec.defstruct(
    "_SeparationWire",
    [(f.name, _bounded(SEPARATION_RANGE), f.default) for f in fields(SeparationParams)],
    frozen=True,
)


class MissionWire(msgspec.Struct, frozen=True, kw_only=True, omit_defaults=True):
    """The mission as it travels (:class:`Mission`); the policies are left out at their
    defaults."""

    format: Literal[MISSION_FORMAT]
    fleet: Annotated[str, msgspec.Meta(min_length=1)]
    version: Annotated[int, msgspec.Meta(ge=0, lt=2**53)]
    phase: MissionPhase
    dim: Literal[2, 3]
    altitude_m: Coord
    epsilon: _bounded((-0.5, 0.5))
    setpoint_rate_hz: _bounded(SETPOINT_RATE_HZ_RANGE)
    time_scale: _bounded(TIME_SCALE_RANGE)
    sensor_margin_m: Coord = 0.0
    stale_after_s: _bounded(STALE_AFTER_S_RANGE)
    agents: Annotated[dict[AgentId, _AgentWire], msgspec.Meta(min_length=1, max_length=200_000)]
    separation: _SeparationWire | None = None
    on_gcs_loss: Literal[GCS_LOSS_POLICIES] | None = None
    centroid: Literal[CENTROID_FORMS] | None = None


_MISSION = msgspec.json.Decoder(MissionWire)
