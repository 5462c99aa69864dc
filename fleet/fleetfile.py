"""The fleet file: the one source of a mission.

A TOML file with five tables; every field but the mission's geometry has a default. Loading
validates everything and builds the coverage network, so a fleet that loads can be planned and
flown. Every error is one line naming the file and the field, e.g.
``deploy/fleet.toml: mission.core: the core is not strictly inside the leading polygon``.

    [fleet]      name
    [mission]    boundary, core, layers, altitude_m, epsilon, centroid, setpoint_rate_hz,
                 regeneration_sigma_m, regeneration_resolution, faces (n = 3),
                 on_gcs_loss ("continue" | "hold"),
                 pole | poles | gains, and [mission.leaders] / [mission.followers] overrides,
                 [mission.separation] enabled, min_m, margin_m, horizon_s, brake_m_s2,
                 sense_m
    [vehicles]   spawn ("grid" | "list"), spacing_m, origin, mavlink_host, mavlink_base_port,
                 signing_key_file (a MAVLink 2 key in its own file),
                 mavlink_port_stride, [[vehicles.vehicle]] per-vehicle overrides
    [world]      targets (built-in shape or CSV path), count, seed, home
    [zenoh]      router, config

The tables as written are :mod:`fleet.fleetschema`'s Structs (types, bounds, defaults; a field
error is worded by :mod:`fleet.fielderrors`), the loaded fleet's types :mod:`fleet.fleetmodel`'s,
and the ``[mission]`` table is built by :mod:`fleet.missiontable`; this module reads the file,
decodes it and checks what crosses tables (the network, ports, spawns, files).
"""

from __future__ import annotations

import logging
import re
import tomllib
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from covernet.errors import CovernetError, GeometryError
from covernet.layout import grid_positions, reference_grid
from covernet.network import Network, build_network
from covernet.targets import BUILTIN_SHAPES
from fleet.errors import FleetFileError
from fleet.fielderrors import describe

# the `X as X` imports are re-exports: callers import these names from fleet.fleetfile
from fleet.fleetmodel import Fleet as Fleet
from fleet.fleetmodel import Home as Home
from fleet.fleetmodel import MissionSpec as MissionSpec
from fleet.fleetmodel import Vehicle as Vehicle
from fleet.fleetmodel import WorldSpec as WorldSpec
from fleet.fleetmodel import ZenohSettings as ZenohSettings
from fleet.fleetmodel import builtin_for as builtin_for
from fleet.fleetmodel import polygon_inradius as polygon_inradius
from fleet.fleetschema import (
    MAX_SYSTEM_ID,
    NAME_PATTERN,
    FleetFileDoc,
    VehicleEntry,
    VehiclesTable,
    WorldTable,
    ZenohTable,
)
from fleet.missiontable import DEFAULT_GAINS as DEFAULT_GAINS
from fleet.missiontable import mission_spec
from fleet.signing import SigningKeyError, read_key_file, world_readable

log = logging.getLogger(__name__)

#: A fleet file is a few kB; one larger than this is refused before it is parsed.
MAX_FLEET_FILE_BYTES = 1_000_000
#: The built-in default mission, shipped with the repository.
DEFAULT_FLEET_PATH = Path(__file__).resolve().parent.parent / "deploy" / "fleet.toml"

NAME_RE = re.compile(NAME_PATTERN)
#: Keys refused on purpose, and why (any other unknown key "is not a known field").
REFUSED_KEYS = {
    "vehicles.signing_key": "never put the key in the fleet file: name a file with signing_key_file"
}


def _network(path: Path, mission: MissionSpec) -> Network:
    try:
        return build_network(
            mission.boundary, mission.core, mission.layers, mission.altitude_m, mission.faces
        )
    except CovernetError as exc:
        part = exc.part if isinstance(exc, GeometryError) else "boundary"
        raise FleetFileError(f"{path}: mission.{part}: {exc}") from None


def _fail(path: Path, where: str, message: str) -> FleetFileError:
    return FleetFileError(f"{path}: {where}: {message}")


def _signing_key(path: Path, name: str | None) -> tuple[bytes | None, Path | None]:
    """``signing_key_file``: the key is read from its own file (relative to the fleet file)."""
    if name is None:
        return None, None
    key_path = (path.parent / name).resolve()
    try:
        key = read_key_file(key_path)
    except SigningKeyError as exc:
        raise _fail(path, "vehicles.signing_key_file", str(exc)) from None
    if world_readable(key_path):
        log.warning("%s: others than its owner can read this signing key (chmod 600 it)", key_path)
    return key, key_path


def _overrides(path: Path, entries: list[VehicleEntry], count: int) -> dict[int, VehicleEntry]:
    overrides: dict[int, VehicleEntry] = {}
    for k, entry in enumerate(entries):
        if entry.id > count:
            raise _fail(path, f"vehicles.vehicle[{k}].id", f"must be an agent id 1..{count} (got {entry.id})")
        if entry.id in overrides:
            raise _fail(path, f"vehicles.vehicle[{k}].id", f"agent {entry.id} is listed twice")
        overrides[entry.id] = entry
    return overrides


def _vehicles(path: Path, t: VehiclesTable, network: Network, spawns: bool) -> tuple[Vehicle, ...]:
    count = network.n_agents
    base, stride = t.mavlink_base_port, t.mavlink_port_stride
    if base + stride * (count - 1) > 65535:
        raise _fail(
            path,
            "vehicles.mavlink_base_port",
            f"{count} vehicles {stride} ports apart from {base} run past port 65535",
        )
    overrides = _overrides(path, t.vehicle, count)
    xy: np.ndarray | None = None
    if t.spawn == "grid" and spawns:
        origin = (float(t.origin[0]), float(t.origin[1]))
        xy = reference_grid(network, t.spacing_m, origin) if count > 1 else grid_positions(1, t.spacing_m)
    elif t.spawn != "grid":
        missing = [a for a in range(1, count + 1) if a not in overrides or overrides[a].spawn is None]
        if missing:
            raise _fail(
                path,
                "vehicles.vehicle",
                f"spawn = 'list' needs a spawn for every vehicle; agent {missing[0]} has none",
            )
        xy = np.array([overrides[a].spawn for a in range(1, count + 1)], dtype=float)
    vehicles = []
    for agent in range(1, count + 1):
        entry = overrides.get(agent, VehicleEntry(id=agent))
        sid = agent if count <= MAX_SYSTEM_ID else (agent - 1) % MAX_SYSTEM_ID + 1
        spawn_xy = None if xy is None else (float(xy[agent - 1, 0]), float(xy[agent - 1, 1]))
        vehicles.append(
            Vehicle(
                agent,
                entry.system_id if entry.system_id is not None else sid,
                entry.host if entry.host is not None else t.mavlink_host,
                entry.port if entry.port is not None else base + stride * (agent - 1),
                spawn_xy if entry.spawn is None else (float(entry.spawn[0]), float(entry.spawn[1])),
            )
        )
    _check_apart(path, vehicles, spawns)
    return tuple(vehicles)


def _check_apart(path: Path, vehicles: list[Vehicle], spawns: bool) -> None:
    """No two vehicles share an endpoint or (``spawns``) spawn within 1 m of each other."""
    endpoints: dict[tuple[str, int], int] = {}
    for v in vehicles:
        key = (v.host, v.port)
        if key in endpoints:
            raise _fail(
                path,
                "vehicles",
                f"agents {endpoints[key]} and {v.agent_id} share the endpoint {v.host}:{v.port}",
            )
        endpoints[key] = v.agent_id
    if not spawns:
        return
    spawn_arr = np.array([v.spawn_xy for v in vehicles])
    if len(spawn_arr) > 1:
        from scipy.spatial import cKDTree

        dist, idx = cKDTree(spawn_arr).query(spawn_arr, k=2)
        j = int(np.argmin(dist[:, 1]))
        if dist[j, 1] < 1.0:
            other = int(idx[j, 1]) if int(idx[j, 1]) != j else int(idx[j, 0])  # two at one spot
            a, b = sorted((j + 1, other + 1))
            raise _fail(path, "vehicles", f"agents {a} and {b} spawn {dist[j, 1]:.2f} m apart (at least 1 m)")


def _world(path: Path, t: WorldTable) -> WorldSpec:
    target_path = None
    if t.targets not in BUILTIN_SHAPES:
        target_path = (
            (path.parent / t.targets).resolve() if not Path(t.targets).is_absolute() else Path(t.targets)
        )
        if not target_path.is_file():
            raise _fail(
                path,
                "world.targets",
                f"{t.targets!r} is neither a built-in shape ({', '.join(BUILTIN_SHAPES)}) nor a readable file",
            )
    h = t.home
    home = Home(float(h.latitude_deg), float(h.longitude_deg), float(h.altitude_m))
    return WorldSpec(t.targets, target_path, t.count, t.seed, home)


def _zenoh(path: Path, t: ZenohTable) -> ZenohSettings:
    config_path = None
    if t.config is not None:
        config_path = (path.parent / t.config).resolve()
        if not config_path.is_file():
            raise _fail(path, "zenoh.config", f"{t.config!r} is not a readable file")
    return ZenohSettings(t.router, config_path)


def _decode(path: Path, raw: dict[str, Any]) -> FleetFileDoc:
    """``raw`` as the fleet file's Structs (types, bounds, unknown keys).

    Raises:
        FleetFileError: ``<file>: <table>.<key>: <what is wrong>``.
    """
    try:
        doc = msgspec.convert(raw, FleetFileDoc, strict=True)
    except msgspec.ValidationError as exc:
        raise FleetFileError(f"{path}: {describe(exc, FleetFileDoc, raw, REFUSED_KEYS)}") from None
    if not NAME_RE.fullmatch(doc.fleet.name):  # the pattern's $ lets a final newline through
        raise _fail(
            path,
            "fleet.name",
            f"must be 1-64 letters, digits, '-' or '_', a Zenoh key segment (got {doc.fleet.name!r})",
        )
    return doc


def load(path: str | Path | None = None, *, spawns: bool = True) -> Fleet:
    """Load and validate a fleet file.

    Args:
        path: the TOML file; None loads the built-in default mission (``deploy/fleet.toml``).
        spawns: work out the spawn grid (an assignment by scipy) and check the spawns apart;
            False leaves a grid's spawns out (``Vehicle.spawn_xy`` None), for the bridges,
            which need only the vehicles' links.

    Raises:
        FleetFileError: one line naming the file and the field.
    """
    path = Path(path) if path is not None else DEFAULT_FLEET_PATH
    try:
        with path.open("rb") as f:
            data = f.read(MAX_FLEET_FILE_BYTES + 1)
    except FileNotFoundError:
        raise FleetFileError(f"{path}: no such fleet file") from None
    except OSError as exc:
        raise FleetFileError(f"{path}: cannot read the fleet file ({exc.strerror or exc})") from None
    if len(data) > MAX_FLEET_FILE_BYTES:
        raise FleetFileError(f"{path}: not a fleet file (over {MAX_FLEET_FILE_BYTES:,} bytes)")
    try:
        raw = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise FleetFileError(f"{path}: cannot read the fleet file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise FleetFileError(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:
        raise FleetFileError(f"{path}: not a fleet file (tables or arrays nested too deeply)") from None
    doc = _decode(path, raw)
    mission = mission_spec(path, doc.mission)
    network = _network(path, mission)
    signing_key, signing_key_path = _signing_key(path, doc.vehicles.signing_key_file)
    vehicles = _vehicles(path, doc.vehicles, network, spawns)
    world = _world(path, doc.world)
    zenoh = _zenoh(path, doc.zenoh)
    return Fleet(
        path, doc.fleet.name, mission, network, vehicles, world, zenoh, raw, signing_key, signing_key_path
    )
