"""The loaded fleet: the frozen dataclasses of a validated fleet file (its tables, and the
:class:`Fleet` they make), and the placing of a built-in target shape on the mission
(:func:`builtin_for`).

:func:`fleet.fleetfile.load` builds them; everything downstream (planning, the gcs, the sitl,
the bridges) reads a :class:`Fleet`. Positions are map frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from covernet import geometry
from covernet.errors import CovernetError
from covernet.gains import Gains
from covernet.network import Network
from covernet.separation import SeparationParams
from covernet.targets import Targets, builtin, load_csv
from fleet.errors import FleetFileError


@dataclass(frozen=True)
class MissionSpec:
    """The ``[mission]`` table.

    Attributes:
        boundary: ``(N_B, n)`` leading polytope vertices, map frame, metres.
        core: ``(n,)`` core leader position.
        layers: follower layers ``M``.
        altitude_m: flight altitude above home for n = 2.
        epsilon: lower bound on learned weights.
        centroid: ``"weighted"`` or ``"count"``.
        setpoint_rate_hz: the bridges' decision and setpoint rate.
        leader_gains, follower_gains: the tracking law's gains.
        regeneration_sigma_m, regeneration_resolution: of the empty-zone regeneration.
        faces: ``(F, 3)`` 0-based boundary triangles for n = 3 (None: convex hull).
        separation: how vehicles keep apart (:mod:`covernet.separation`); None flies the
            paper's law as written (``[mission.separation] enabled = false``).
        on_gcs_loss: what the bridges do in coverage when the ground station vanishes:
            ``"continue"`` (the law is decentralized: keep covering) or ``"hold"`` (hold
            position until a ground station is back).
    """

    boundary: np.ndarray
    core: np.ndarray
    layers: int
    altitude_m: float
    epsilon: float
    centroid: str
    setpoint_rate_hz: float
    leader_gains: Gains
    follower_gains: Gains
    regeneration_sigma_m: float
    regeneration_resolution: int
    faces: np.ndarray | None
    separation: SeparationParams | None = None
    on_gcs_loss: str = "continue"

    @property
    def dim(self) -> int:
        """The mission's dimension n: 2 (a polygon) or 3 (a polyhedron)."""
        return int(self.boundary.shape[1])


@dataclass(frozen=True)
class Vehicle:
    """One vehicle: the agent it flies and where its MAVLink endpoint listens."""

    agent_id: int
    system_id: int
    host: str
    port: int
    spawn_xy: tuple[float, float] | None  # None: loaded without its spawns


@dataclass(frozen=True)
class Home:
    """The map frame's origin on the globe (WGS-84), and its altitude above mean sea level."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float


@dataclass(frozen=True)
class WorldSpec:
    """The ``[world]`` table: the targets no agent is given, and where home is."""

    targets: str
    targets_path: Path | None
    count: int
    seed: int
    home: Home


@dataclass(frozen=True)
class ZenohSettings:
    """The ``[zenoh]`` table: the router every process connects to (client mode)."""

    router: str
    config: Path | None


@dataclass(frozen=True)
class Fleet:
    """A loaded, validated fleet file."""

    path: Path
    name: str
    mission: MissionSpec
    network: Network
    vehicles: tuple[Vehicle, ...]
    world: WorldSpec
    zenoh: ZenohSettings
    raw: dict[str, Any] = field(repr=False, default_factory=dict)
    #: The MAVLink 2 signing key of every vehicle link (``[vehicles] signing_key_file``), or None.
    signing_key: bytes | None = field(repr=False, default=None)
    #: Where that key was read from.
    signing_key_path: Path | None = None

    def vehicle(self, agent_id: int) -> Vehicle:
        """The vehicle of agent ``agent_id`` (1-based)."""
        return self.vehicles[agent_id - 1]

    def spawn_positions(self) -> np.ndarray:
        """``(N, 3)`` map-frame start positions at mission altitude (n = 2) or at the spawn
        height of the polytope's lowest vertex (n = 3)."""
        if any(v.spawn_xy is None for v in self.vehicles):
            raise ValueError(f"{self.path}: loaded without its spawns (fleet.fleetfile.load(spawns=False))")
        xy = np.array([v.spawn_xy for v in self.vehicles])
        z = (
            self.mission.altitude_m
            if self.mission.dim == 2
            else float(self.network.leader_positions[:, 2].min())
        )
        return np.column_stack([xy, np.full(len(xy), z)])

    def targets(self, override: str | Path | None = None) -> Targets:
        """The world's targets, or those of a CSV file that replaces them.

        Raises:
            FleetFileError: for a bad target file (the message names its line).
        """
        try:
            if override is not None:
                return load_csv(override)
            if self.world.targets_path is not None:
                return load_csv(self.world.targets_path)
            return builtin_for(
                self.world.targets, self.mission, self.network, self.world.count, self.world.seed
            )
        except CovernetError as exc:
            where = "--targets" if override is not None else f"{self.path}: world.targets"
            raise FleetFileError(f"{where}: {exc}") from None


def builtin_for(shape: str, mission: MissionSpec, network: Network, count: int, seed: int) -> Targets:
    """A built-in shape placed around the core, scaled to the polytope's inradius about it."""
    leaders = network.leader_positions
    core = leaders[-1]
    if mission.dim == 2:
        scale = polygon_inradius(mission.boundary, mission.core)
        return builtin(shape, count, seed, (float(core[0]), float(core[1])), scale, 0.0)
    v = network.leader_positions[:-1]
    faces = network.faces - 1
    normals = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    inradius = float(np.abs(((core - v[faces[:, 0]]) * normals).sum(1)).min())
    flat = builtin(shape, count, seed, (float(core[0]), float(core[1])), inradius, 0.0)
    rng = np.random.default_rng(seed + 1)
    pos = flat.positions.copy()
    pos[:, 2] = core[2] + 0.5 * inradius * rng.uniform(-1.0, 1.0, len(pos))
    return Targets(pos, flat.intensity, name=shape)


def polygon_inradius(boundary: np.ndarray, core: np.ndarray) -> float:
    """Distance from the core to the nearest edge of a 2-D leading polygon, metres."""
    geometry.check_polygon(boundary, core)
    nxt = np.roll(boundary, -1, axis=0)
    edge = nxt - boundary
    rel = core - boundary
    return float(
        (np.abs(edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0]) / np.hypot(edge[:, 0], edge[:, 1])).min()
    )
