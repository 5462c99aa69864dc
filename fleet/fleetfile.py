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

The loaded fleet's types are :mod:`fleet.fleetmodel`'s, the table reader
:mod:`fleet.tomltable`'s and the ``[mission]`` table :mod:`fleet.missiontable`'s; this module
reads the file and the other tables.
"""

from __future__ import annotations

import logging
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from covernet.errors import CovernetError, GeometryError
from covernet.layout import grid_positions, reference_grid
from covernet.network import Network, build_network
from covernet.targets import BUILTIN_SHAPES
from fleet.errors import FleetFileError

# the `X as X` imports are re-exports: callers import these names from fleet.fleetfile
from fleet.fleetmodel import Fleet as Fleet
from fleet.fleetmodel import Home as Home
from fleet.fleetmodel import MissionSpec as MissionSpec
from fleet.fleetmodel import Vehicle as Vehicle
from fleet.fleetmodel import WorldSpec as WorldSpec
from fleet.fleetmodel import ZenohSettings as ZenohSettings
from fleet.fleetmodel import builtin_for as builtin_for
from fleet.fleetmodel import polygon_inradius as polygon_inradius
from fleet.missiontable import DEFAULT_GAINS as DEFAULT_GAINS
from fleet.missiontable import mission_table
from fleet.signing import SigningKeyError, read_key_file, world_readable
from fleet.tomltable import Table

log = logging.getLogger(__name__)

#: A fleet file is a few kB; one larger than this is refused before it is parsed.
MAX_FLEET_FILE_BYTES = 1_000_000
#: The built-in default mission, shipped with the repository.
DEFAULT_FLEET_PATH = Path(__file__).resolve().parent.parent / "deploy" / "fleet.toml"

NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
MAX_SYSTEM_ID = 254  # 255 is the ground station


def _network(path: Path, mission: MissionSpec) -> Network:
    try:
        return build_network(
            mission.boundary, mission.core, mission.layers, mission.altitude_m, mission.faces
        )
    except CovernetError as exc:
        part = exc.part if isinstance(exc, GeometryError) else "boundary"
        raise FleetFileError(f"{path}: mission.{part}: {exc}") from None


def _port(t: Table, key: str, default: int) -> int:
    port = t.get(key, default, "int")
    if not 1 <= port <= 65535:
        t.fail(key, f"must be a UDP port 1..65535 (got {port})")
    return int(port)


def _signing_key(path: Path, data: dict[str, Any]) -> tuple[bytes | None, Path | None]:
    """``signing_key_file``: the key is read from its own file (relative to the fleet file)."""
    t = Table(path, "vehicles", data)
    if t.has("signing_key"):
        t.fail("signing_key", "never put the key in the fleet file: name a file with signing_key_file")
    name = t.get("signing_key_file", None, "any")
    if name is None:
        return None, None
    if not isinstance(name, str) or not name:
        t.fail("signing_key_file", "must be the path of a key file")
    key_path = (path.parent / name).resolve()
    try:
        key = read_key_file(key_path)
    except SigningKeyError as exc:
        t.fail("signing_key_file", str(exc))
    if world_readable(key_path):
        log.warning("%s: others than its owner can read this signing key (chmod 600 it)", key_path)
    return key, key_path


def _vehicles(path: Path, data: Any, network: Network) -> tuple[Vehicle, ...]:
    t = Table(path, "vehicles", data)
    t.used.add("signing_key_file")
    count = network.n_agents
    spawn = t.get("spawn", "grid", "str")
    if spawn not in ("grid", "list"):
        t.fail("spawn", f"must be 'grid' or 'list' (got {spawn!r})")
    spacing = t.positive("spacing_m", 5.0)
    if spacing > 1000.0:
        t.fail("spacing_m", f"must be at most 1000 m (got {spacing:g})")
    origin = t.point("origin", 2, [0.0, 0.0])
    host = t.get("mavlink_host", "127.0.0.1", "str")
    base = _port(t, "mavlink_base_port", 5760)
    stride = t.get("mavlink_port_stride", 10, "int")
    if stride < 1:
        t.fail("mavlink_port_stride", f"must be >= 1 (got {stride})")
    if base + stride * (count - 1) > 65535:
        t.fail("mavlink_base_port", f"{count} vehicles {stride} ports apart from {base} run past port 65535")
    overrides: dict[int, dict[str, Any]] = {}
    for k, entry in enumerate(t.get("vehicle", [], "list")):
        v = Table(path, f"vehicles.vehicle[{k}]", entry)
        agent = v.get("id", kind="int")
        if not 1 <= agent <= count:
            v.fail("id", f"must be an agent id 1..{count} (got {agent})")
        if agent in overrides:
            v.fail("id", f"agent {agent} is listed twice")
        item: dict[str, Any] = {}
        if v.has("system_id"):
            sid = v.get("system_id", kind="int")
            if not 1 <= sid <= MAX_SYSTEM_ID:
                v.fail("system_id", f"must lie in 1..{MAX_SYSTEM_ID} (got {sid})")
            item["system_id"] = sid
        if v.has("port"):
            item["port"] = _port(v, "port", 0)
        if v.has("host"):
            item["host"] = v.get("host", kind="str")
        if v.has("spawn"):
            item["spawn"] = tuple(float(c) for c in v.point("spawn", 2))
        v.finish()
        overrides[agent] = item
    t.finish()
    if spawn == "grid":
        xy = (
            reference_grid(network, spacing, (float(origin[0]), float(origin[1])))
            if count > 1
            else grid_positions(1, spacing)
        )
    else:
        missing = [a for a in range(1, count + 1) if "spawn" not in overrides.get(a, {})]
        if missing:
            t.fail("vehicle", f"spawn = 'list' needs a spawn for every vehicle; agent {missing[0]} has none")
        xy = np.array([overrides[a]["spawn"] for a in range(1, count + 1)])
    vehicles = []
    for agent in range(1, count + 1):
        item = overrides.get(agent, {})
        sid = item.get("system_id", agent if count <= MAX_SYSTEM_ID else (agent - 1) % MAX_SYSTEM_ID + 1)
        spawn_xy = item.get("spawn", (float(xy[agent - 1, 0]), float(xy[agent - 1, 1])))
        vehicles.append(
            Vehicle(
                agent,
                int(sid),
                item.get("host", host),
                int(item.get("port", base + stride * (agent - 1))),
                spawn_xy,
            )
        )
    endpoints: dict[tuple[str, int], int] = {}
    for v in vehicles:
        key = (v.host, v.port)
        if key in endpoints:
            raise FleetFileError(
                f"{path}: vehicles: agents {endpoints[key]} and {v.agent_id} share the endpoint {v.host}:{v.port}"
            )
        endpoints[key] = v.agent_id
    spawn_arr = np.array([v.spawn_xy for v in vehicles])
    if len(spawn_arr) > 1:
        from scipy.spatial import cKDTree

        dist, idx = cKDTree(spawn_arr).query(spawn_arr, k=2)
        j = int(np.argmin(dist[:, 1]))
        if dist[j, 1] < 1.0:
            a, b = sorted((j + 1, int(idx[j, 1]) + 1))
            raise FleetFileError(
                f"{path}: vehicles: agents {a} and {b} spawn {dist[j, 1]:.2f} m apart (at least 1 m)"
            )
    return tuple(vehicles)


def _world(path: Path, data: Any, dim: int) -> WorldSpec:
    t = Table(path, "world", data)
    spec = t.get("targets", "ellipse", "str")
    target_path = None
    if spec not in BUILTIN_SHAPES:
        target_path = (path.parent / spec).resolve() if not Path(spec).is_absolute() else Path(spec)
        if not target_path.is_file():
            t.fail(
                "targets",
                f"{spec!r} is neither a built-in shape ({', '.join(BUILTIN_SHAPES)}) nor a readable file",
            )
    count = t.get("count", 500, "int")
    if not 1 <= count <= 10_000_000:
        t.fail("count", f"must lie in 1..10000000 (got {count})")
    seed = t.get("seed", 1, "int")
    if not 0 <= seed < 2**63:
        t.fail("seed", f"must be a whole number in 0..2**63-1 (got {seed})")
    h = Table(path, "world.home", t.get("home", {}, "table"))
    lat = h.get("latitude_deg", -35.363261, "float")
    lon = h.get("longitude_deg", 149.165230, "float")
    alt = h.get("altitude_m", 584.0, "float")
    if not -90 <= lat <= 90:
        h.fail("latitude_deg", f"must lie in [-90, 90] (got {lat})")
    if not -180 <= lon <= 180:
        h.fail("longitude_deg", f"must lie in [-180, 180] (got {lon})")
    h.finish()
    t.finish()
    return WorldSpec(spec, target_path, int(count), int(seed), Home(float(lat), float(lon), float(alt)))


def _zenoh(path: Path, data: Any) -> ZenohSettings:
    t = Table(path, "zenoh", data)
    router = t.get("router", "tcp/127.0.0.1:7447", "str")
    if not re.match(r"^(tcp|udp|tls|quic|unixsock-stream|ws)/.+", router):
        t.fail("router", f"must be a Zenoh endpoint like tcp/127.0.0.1:7447 (got {router!r})")
    config = t.get("config", None, "any")
    config_path = None
    if config is not None:
        if not isinstance(config, str):
            t.fail("config", "must be a path to a Zenoh JSON5 config")
        config_path = (path.parent / config).resolve()
        if not config_path.is_file():
            t.fail("config", f"{config!r} is not a readable file")
    t.finish()
    return ZenohSettings(router, config_path)


def load(path: str | Path | None = None) -> Fleet:
    """Load and validate a fleet file.

    Args:
        path: the TOML file; None loads the built-in default mission (``deploy/fleet.toml``).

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
    top = Table(path, "fleet file", raw)
    fleet_t = Table(path, "fleet", top.get("fleet", kind="table"))
    name = fleet_t.get("name", kind="str")
    if not NAME_RE.match(name):
        fleet_t.fail(
            "name", f"must be 1-64 letters, digits, '-' or '_' (it is a Zenoh key segment; got {name!r})"
        )
    fleet_t.finish()
    mission = mission_table(path, top.get("mission", kind="table"))
    network = _network(path, mission)
    vehicles_table = top.get("vehicles", {}, "table")
    signing_key, signing_key_path = _signing_key(path, vehicles_table)
    vehicles = _vehicles(path, vehicles_table, network)
    world = _world(path, top.get("world", {}, "table"), mission.dim)
    zenoh = _zenoh(path, top.get("zenoh", {}, "table"))
    for key in sorted(set(raw) - top.used):
        raise FleetFileError(f"{path}: {key}: is not a known table")
    return Fleet(path, name, mission, network, vehicles, world, zenoh, raw, signing_key, signing_key_path)
