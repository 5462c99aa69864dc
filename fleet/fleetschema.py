"""The fleet file's tables as they are written: one ``msgspec`` Struct per TOML table, with the
types, bounds and defaults of every field (the JSON schema ``covernet.FleetFile`` is generated
from them, :mod:`fleet.schemas`).

What a Struct cannot say (the geometry, counts against the network, ports, files) is checked
where the loaded fleet is built (:mod:`fleet.fleetfile`, :mod:`fleet.missiontable`). A field's
``Meta(extra={"error": ...})`` (any error under it) or ``{"bounds": ...}`` (a value out of range)
is the message :mod:`fleet.fielderrors` gives for it instead of the generic one.
"""

from __future__ import annotations

import sys
from typing import Annotated, Literal

import msgspec

from covernet.separation import SeparationParams
from fleet.codecbase import MAX_COORD_M
from fleet.ids import MAX_AGENT_ID
from fleet.missioncodec import (
    CENTROID_FORMS,
    GCS_LOSS_POLICIES,
    SEPARATION_RANGE,
    SETPOINT_RATE_HZ_RANGE,
)

__all__ = [
    "FleetFileDoc",
    "FleetTable",
    "GainsTable",
    "HomeTable",
    "MissionTable",
    "SeparationTable",
    "VehicleEntry",
    "VehiclesTable",
    "WorldTable",
    "ZenohTable",
]

Meta = msgspec.Meta

#: A fleet's name: a Zenoh key segment (``covernet/<name>/...``).
NAME_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"
#: A Zenoh endpoint: ``<protocol>/<address>``.
ROUTER_PATTERN = r"^(tcp|udp|tls|quic|unixsock-stream|ws)/.+"
MAX_SYSTEM_ID = 254  # 255 is the ground station
#: Epsilon's bound for the smallest dimension (n = 2); an n-D mission's is 1/(n + 1).
EPSILON_BELOW = 1.0 / 3.0

#: Any finite number (TOML also spells inf and nan).
Finite = Annotated[
    float, Meta(ge=-sys.float_info.max, le=sys.float_info.max, extra={"bounds": "must be a finite number"})
]
#: A map coordinate, metres.
Coord = Annotated[
    float,
    Meta(
        ge=-MAX_COORD_M,
        le=MAX_COORD_M,
        extra={"bounds": f"coordinates must lie within {MAX_COORD_M:g} m of the map's origin"},
    ),
]
#: A point of a 2-D or 3-D mission, metres.
Point = Annotated[list[Coord], Meta(min_length=2, max_length=3)]
Point2 = tuple[Coord, Coord]
#: A complex pole [real, imaginary]: a list, as msgspec 0.23 crashes (SIGSEGV) on a union of a
#: constrained float and a tuple.
Complex = Annotated[list[Finite], Meta(min_length=2, max_length=2)]
Port = Annotated[int, Meta(ge=1, le=65535, extra={"bounds": "must be a UDP port 1..65535"})]
#: A separation length, speed or time, within what the mission message carries.
SepValue = Annotated[float, Meta(ge=0.0, le=SEPARATION_RANGE[1])]
SepPositive = Annotated[float, Meta(gt=0.0, le=SEPARATION_RANGE[1])]

_DEFAULT_SEPARATION = SeparationParams()
_STRUCT = {"frozen": True, "kw_only": True, "forbid_unknown_fields": True}


class FleetTable(msgspec.Struct, **_STRUCT):
    """``[fleet]``: the fleet's name, which every Zenoh key carries."""

    name: Annotated[
        str,
        Meta(
            pattern=NAME_PATTERN,
            description="a Zenoh key segment: covernet/<name>/...",
            extra={"error": "must be 1-64 letters, digits, '-' or '_', a Zenoh key segment"},
        ),
    ]


class GainsTable(msgspec.Struct, **_STRUCT):
    """The tracking law's gains: one of a quadruple real pole, four poles or four gains."""

    pole: Annotated[Finite, Meta(description="quadruple real pole, rad/s")] | None = None
    poles: (
        Annotated[
            list[Finite | Complex],
            Meta(
                description="four poles, rad/s: a number or [real, imaginary]",
                extra={"error": "each pole is a number or [real, imaginary]"},
            ),
        ]
        | None
    ) = None
    gains: (
        Annotated[
            list[Finite],
            Meta(min_length=4, max_length=4, extra={"error": "must be four numbers [k1, k2, k3, k4]"}),
        ]
        | None
    ) = None


class SeparationTable(msgspec.Struct, **_STRUCT):
    """``[mission.separation]``: how the vehicles keep apart (:class:`SeparationParams`)."""

    enabled: Annotated[bool, Meta(description="false flies the paper's law as written")] = True
    min_m: SepPositive = _DEFAULT_SEPARATION.min_m
    margin_m: SepValue = _DEFAULT_SEPARATION.margin_m
    horizon_s: SepValue = _DEFAULT_SEPARATION.horizon_s
    brake_m_s2: SepPositive = _DEFAULT_SEPARATION.brake_m_s2
    sense_m: SepPositive = _DEFAULT_SEPARATION.sense_m
    max_speed_m_s: SepValue = _DEFAULT_SEPARATION.max_speed_m_s


class MissionTable(GainsTable, **_STRUCT):
    """``[mission]``: the leading polytope and the law's parameters (``pole`` | ``poles`` |
    ``gains`` here set both roles' gains)."""

    boundary: Annotated[
        list[Point],
        Meta(
            description="leading polygon (counter-clockwise) or polyhedron vertices, map frame, metres",
            extra={"error": "must be a list of [x, y] or [x, y, z] points"},
        ),
    ]
    core: Annotated[
        Point,
        Meta(
            description="the core leader, map frame, metres",
            extra={"error": "must be a point [x, y] or [x, y, z]"},
        ),
    ]
    layers: Annotated[
        int,
        Meta(
            ge=1,
            le=10,
            description="follower layers M",
            extra={"bounds": "must lie in 1..10 (more layers would be over 10^5 agents per sector)"},
        ),
    ]
    altitude_m: Annotated[float, Meta(gt=0.0, le=MAX_COORD_M)] = 10.0
    epsilon: Annotated[
        float,
        Meta(
            ge=0.0,
            lt=EPSILON_BELOW,
            description="lower bound on every learned weight, below 1/(n + 1)",
            extra={"bounds": "must lie in [0, 1/(n + 1)) for an n-D mission"},
        ),
    ] = 1e-3
    centroid: Literal[CENTROID_FORMS] = "weighted"
    setpoint_rate_hz: Annotated[float, Meta(ge=SETPOINT_RATE_HZ_RANGE[0], le=SETPOINT_RATE_HZ_RANGE[1])] = (
        20.0
    )
    regeneration_sigma_m: Annotated[float, Meta(ge=1e-3, le=MAX_COORD_M)] = 2.0
    regeneration_resolution: Annotated[int, Meta(ge=1, le=40)] = 6
    faces: (
        Annotated[
            list[Annotated[list[Annotated[int, Meta(ge=1, le=2**31)]], Meta(min_length=3, max_length=3)]],
            Meta(
                description="boundary triangles of a polyhedron, 1-based vertex numbers",
                extra={"error": "must be a list of [a, b, c] vertex numbers (1-based)"},
            ),
        ]
        | None
    ) = None
    on_gcs_loss: Literal[GCS_LOSS_POLICIES] = "continue"
    leaders: GainsTable = msgspec.field(default_factory=GainsTable)
    followers: GainsTable = msgspec.field(default_factory=GainsTable)
    separation: SeparationTable = msgspec.field(default_factory=SeparationTable)


class VehicleEntry(msgspec.Struct, **_STRUCT):
    """``[[vehicles.vehicle]]``: one agent's vehicle, where it differs from the fleet's rule."""

    id: Annotated[
        int, Meta(ge=1, le=MAX_AGENT_ID, extra={"bounds": "must be an agent id 1..N (the fleet's size)"})
    ]
    system_id: Annotated[int, Meta(ge=1, le=MAX_SYSTEM_ID)] | None = None
    port: Port | None = None
    host: str | None = None
    spawn: Annotated[Point2, Meta(extra={"error": "must be a point of 2 numbers"})] | None = None


class VehiclesTable(msgspec.Struct, **_STRUCT):
    """``[vehicles]``: where each vehicle spawns and where its MAVLink endpoint listens (agent
    i on ``mavlink_base_port + mavlink_port_stride * (i - 1)``)."""

    spawn: Literal["grid", "list"] = "grid"
    spacing_m: Annotated[float, Meta(gt=0.0, le=1000.0)] = 5.0
    origin: Annotated[Point2, Meta(extra={"error": "must be a point of 2 numbers"})] = (0.0, 0.0)
    mavlink_host: str = "127.0.0.1"
    mavlink_base_port: Port = 5760
    mavlink_port_stride: Annotated[int, Meta(ge=1, le=65535)] = 10
    signing_key_file: (
        Annotated[
            str,
            Meta(
                min_length=1,
                description="the MAVLink 2 signing key's own file, relative to the fleet file",
                extra={"error": "must be the path of a key file"},
            ),
        ]
        | None
    ) = None
    vehicle: list[VehicleEntry] = []


class HomeTable(msgspec.Struct, **_STRUCT):
    """``[world.home]``: the map frame's origin on the globe (WGS-84; altitude above MSL)."""

    latitude_deg: Annotated[float, Meta(ge=-90.0, le=90.0)] = -35.363261
    longitude_deg: Annotated[float, Meta(ge=-180.0, le=180.0)] = 149.165230
    altitude_m: Finite = 584.0


class WorldTable(msgspec.Struct, **_STRUCT):
    """``[world]``: the sitl's targets (a built-in shape or a CSV file) and home."""

    targets: Annotated[
        str, Meta(description="ellipse | circles | triangle | uniform, or a CSV file (x,y,z,intensity)")
    ] = "ellipse"
    count: Annotated[int, Meta(ge=1, le=10_000_000)] = 500
    seed: Annotated[
        int, Meta(ge=0, le=2**63 - 1, extra={"bounds": "must be a whole number in 0..2**63-1"})
    ] = 1
    home: HomeTable = msgspec.field(default_factory=HomeTable)


class ZenohTable(msgspec.Struct, **_STRUCT):
    """``[zenoh]``: the router every process connects to, and an optional config file."""

    router: Annotated[
        str,
        Meta(
            pattern=ROUTER_PATTERN,
            extra={"error": "must be a Zenoh endpoint like tcp/127.0.0.1:7447"},
        ),
    ] = "tcp/127.0.0.1:7447"
    config: (
        Annotated[
            str,
            Meta(
                description="relative to the fleet file",
                extra={"error": "must be a path to a Zenoh JSON5 config"},
            ),
        ]
        | None
    ) = None


class FleetFileDoc(msgspec.Struct, **_STRUCT):
    """A whole fleet file: every table but ``[fleet]`` and ``[mission]`` may be left out."""

    fleet: FleetTable
    mission: MissionTable
    vehicles: VehiclesTable = msgspec.field(default_factory=VehiclesTable)
    world: WorldTable = msgspec.field(default_factory=WorldTable)
    zenoh: ZenohTable = msgspec.field(default_factory=ZenohTable)
