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
"""

from __future__ import annotations

import logging
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from covernet import geometry
from covernet.errors import CovernetError, GainError, GeometryError
from covernet.gains import Gains, gains_from_poles
from covernet.layout import grid_positions, reference_grid
from covernet.network import Network, build_network
from covernet.separation import SeparationParams
from covernet.targets import BUILTIN_SHAPES, Targets, builtin, load_csv
from fleet.codecs import GCS_LOSS_POLICIES, SETPOINT_RATE_HZ_RANGE
from fleet.errors import FleetFileError
from fleet.signing import SigningKeyError, read_key_file, world_readable

log = logging.getLogger(__name__)

#: A fleet file is a few kB; one larger than this is refused before it is parsed.
MAX_FLEET_FILE_BYTES = 1_000_000
#: The built-in default mission, shipped with the repository.
DEFAULT_FLEET_PATH = Path(__file__).resolve().parent.parent / "deploy" / "fleet.toml"

#: Quadruple real poles of the tracking law, rad/s, when the fleet file gives none: leaders
#: slower (they travel furthest), followers faster (each layer tracks the one before it).
DEFAULT_GAINS = {"leaders": gains_from_poles([-2.5] * 4), "followers": gains_from_poles([-3.5] * 4)}

NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
MAX_SYSTEM_ID = 254  # 255 is the ground station


@dataclass(frozen=True)
class Mission:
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
        return int(self.boundary.shape[1])


@dataclass(frozen=True)
class Vehicle:
    """One vehicle: the agent it flies and where its MAVLink endpoint listens."""

    agent_id: int
    system_id: int
    host: str
    port: int
    spawn_xy: tuple[float, float]


@dataclass(frozen=True)
class Home:
    """The map frame's origin on the globe (WGS-84), and its altitude above mean sea level."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float


@dataclass(frozen=True)
class World:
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
    mission: Mission
    network: Network
    vehicles: tuple[Vehicle, ...]
    world: World
    zenoh: ZenohSettings
    raw: dict[str, Any] = field(repr=False, default_factory=dict)
    #: The MAVLink 2 signing key of every vehicle link (``[vehicles] signing_key_file``), or None.
    signing_key: bytes | None = field(repr=False, default=None)
    #: Where that key was read from.
    signing_key_path: Path | None = None

    def vehicle(self, agent_id: int) -> Vehicle:
        return self.vehicles[agent_id - 1]

    def spawn_positions(self) -> np.ndarray:
        """``(N, 3)`` map-frame start positions at mission altitude (n = 2) or at the spawn
        height of the polytope's lowest vertex (n = 3)."""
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


def builtin_for(shape: str, mission: Mission, network: Network, count: int, seed: int) -> Targets:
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


class _Table:
    """Reads one TOML table, naming fields in errors and rejecting unknown keys."""

    def __init__(self, path: Path, prefix: str, data: Any) -> None:
        self.path = path
        self.prefix = prefix
        if data is None:
            data = {}
        if not isinstance(data, dict):
            self.fail(None, "must be a table")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def where(self, key: str | None) -> str:
        return f"{self.prefix}.{key}" if key else self.prefix

    def fail(self, key: str | None, message: str) -> None:
        raise FleetFileError(f"{self.path}: {self.where(key)}: {message}")

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, default: Any = ..., kind: str = "any") -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                self.fail(key, "is required")
            return default
        value = self.data[key]
        checks = {
            "str": lambda v: isinstance(v, str),
            "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
            "float": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
            "list": lambda v: isinstance(v, list),
            "table": lambda v: isinstance(v, dict),
            "any": lambda v: True,
        }
        names = {
            "str": "a string",
            "int": "a whole number",
            "float": "a finite number",
            "list": "a list",
            "table": "a table",
        }
        if not checks[kind](value):
            self.fail(key, f"must be {names[kind]} (got {value!r})")
        return value

    def positive(self, key: str, default: Any = ...) -> float:
        value = self.get(key, default, "float")
        if not value > 0:
            self.fail(key, f"must be > 0 (got {value!r})")
        return float(value)

    def points(self, key: str, dims: tuple[int, ...], default: Any = ...) -> np.ndarray:
        value = self.get(key, default, "list")
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            self.fail(key, "must be a list of [x, y] or [x, y, z] points")
        if arr.ndim != 2 or arr.shape[1] not in dims or not np.isfinite(arr).all():
            self.fail(key, f"must be a list of points with {' or '.join(map(str, dims))} finite coordinates")
        if np.abs(arr).max(initial=0.0) > geometry.MAX_COORD_M:
            self.fail(key, f"coordinates must lie within {geometry.MAX_COORD_M:g} m of the map's origin")
        return arr

    def point(self, key: str, dim: int, default: Any = ...) -> np.ndarray:
        value = self.get(key, default, "list")
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            self.fail(key, f"must be a point of {dim} numbers")
        if arr.shape != (dim,) or not np.isfinite(arr).all():
            self.fail(key, f"must be a point of {dim} finite numbers (got {value!r})")
        if np.abs(arr).max() > geometry.MAX_COORD_M:
            self.fail(key, f"coordinates must lie within {geometry.MAX_COORD_M:g} m of the map's origin")
        return arr

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            self.fail(unknown[0], "is not a known field")


def _gains(table: _Table, fallback: Gains | None) -> Gains:
    given = [k for k in ("pole", "poles", "gains") if table.has(k)]
    if len(given) > 1:
        table.fail(given[1], f"give only one of pole, poles and gains (also got {given[0]})")
    try:
        if not given:
            if fallback is None:
                table.fail("pole", "is required (or poles, or gains)")
            return fallback  # type: ignore[return-value]
        key = given[0]
        if key == "pole":
            pole = table.get("pole", kind="float")
            return gains_from_poles([pole] * 4)
        if key == "poles":
            raw = table.get("poles", kind="list")
            poles: list[complex] = []
            for p in raw:
                if isinstance(p, (int, float)) and not isinstance(p, bool):
                    poles.append(complex(p))
                elif isinstance(p, list) and len(p) == 2 and all(isinstance(c, (int, float)) for c in p):
                    poles.append(complex(p[0], p[1]))
                else:
                    table.fail("poles", "each pole is a number or [real, imaginary]")
            return gains_from_poles(poles)
        raw = table.get("gains", kind="list")
        if len(raw) != 4 or not all(isinstance(k, (int, float)) and not isinstance(k, bool) for k in raw):
            table.fail("gains", "must be four numbers [k1, k2, k3, k4]")
        return Gains(*(float(k) for k in raw))
    except GainError as exc:
        table.fail(given[0], str(exc))
    raise AssertionError("unreachable")


def _mission(path: Path, data: Any) -> Mission:
    t = _Table(path, "mission", data)
    boundary = t.points("boundary", (2, 3))
    dim = boundary.shape[1]
    core = t.point("core", dim)
    layers = t.get("layers", kind="int")
    if layers < 1:
        t.fail("layers", f"must be >= 1 (got {layers})")
    if layers > 10:
        t.fail("layers", f"must be <= 10 ({layers} layers would be over 10^5 agents per sector)")
    altitude = t.positive("altitude_m", 10.0)
    epsilon = t.get("epsilon", 1e-3, "float")
    if not 0 <= epsilon < 1.0 / (dim + 1):
        t.fail("epsilon", f"must lie in [0, 1/{dim + 1}) (got {epsilon})")
    centroid = t.get("centroid", "weighted", "str")
    if centroid not in ("weighted", "count"):
        t.fail("centroid", f"must be 'weighted' or 'count' (got {centroid!r})")
    rate = t.positive("setpoint_rate_hz", 20.0)
    low_hz, high_hz = SETPOINT_RATE_HZ_RANGE
    if not low_hz <= rate <= high_hz:
        t.fail("setpoint_rate_hz", f"must lie in {low_hz:g}..{high_hz:g} Hz (got {rate:g})")
    sigma = t.positive("regeneration_sigma_m", 2.0)
    if not 1e-3 <= sigma <= geometry.MAX_COORD_M:
        t.fail("regeneration_sigma_m", f"must lie in 0.001..{geometry.MAX_COORD_M:g} m (got {sigma:g})")
    resolution = t.get("regeneration_resolution", 6, "int")
    if not 1 <= resolution <= 40:
        t.fail("regeneration_resolution", f"must lie in 1..40 (got {resolution})")
    faces = None
    if t.has("faces"):
        if dim != 3:
            t.fail("faces", "is only for a 3-D leading polyhedron")
        raw = t.get("faces", kind="list")
        try:
            faces = np.array(raw, dtype=int) - 1
        except (TypeError, ValueError):
            t.fail("faces", "must be a list of [a, b, c] vertex numbers (1-based)")
        if faces.ndim != 2 or faces.shape[1] != 3 or (faces < 0).any() or (faces >= len(boundary)).any():
            t.fail("faces", f"must be triangles [a, b, c] of vertex numbers 1..{len(boundary)}")
    base = _gains(t, None) if any(t.has(k) for k in ("pole", "poles", "gains")) else None
    subtables = {}
    for role in ("leaders", "followers"):
        sub = _Table(path, f"mission.{role}", t.get(role, {}, "table"))
        subtables[role] = _gains(sub, base or DEFAULT_GAINS[role])
        sub.finish()
    separation = _separation(_Table(path, "mission.separation", t.get("separation", {}, "table")))
    on_gcs_loss = t.get("on_gcs_loss", "continue", "str")
    if on_gcs_loss not in GCS_LOSS_POLICIES:
        t.fail("on_gcs_loss", f"must be 'continue' or 'hold' (got {on_gcs_loss!r})")
    t.finish()
    return Mission(
        boundary=boundary,
        core=core,
        layers=int(layers),
        altitude_m=altitude,
        epsilon=float(epsilon),
        centroid=centroid,
        setpoint_rate_hz=rate,
        leader_gains=subtables["leaders"],
        follower_gains=subtables["followers"],
        regeneration_sigma_m=sigma,
        regeneration_resolution=int(resolution),
        faces=faces,
        separation=separation,
        on_gcs_loss=on_gcs_loss,
    )


def _separation(t: _Table) -> SeparationParams | None:
    enabled = t.get("enabled", True)
    if not isinstance(enabled, bool):
        t.fail("enabled", f"must be true or false (got {enabled!r})")
    d = SeparationParams()
    values = {
        "min_m": t.positive("min_m", d.min_m),
        "margin_m": t.get("margin_m", d.margin_m, "float"),
        "horizon_s": t.get("horizon_s", d.horizon_s, "float"),
        "brake_m_s2": t.positive("brake_m_s2", d.brake_m_s2),
        "sense_m": t.positive("sense_m", d.sense_m),
        "max_speed_m_s": t.get("max_speed_m_s", d.max_speed_m_s, "float"),
    }
    t.finish()
    try:
        params = SeparationParams(**{k: float(v) for k, v in values.items()})
    except ValueError as exc:
        t.fail(None, str(exc).removeprefix("separation: "))
    return params if enabled else None


def _network(path: Path, mission: Mission) -> Network:
    try:
        return build_network(
            mission.boundary, mission.core, mission.layers, mission.altitude_m, mission.faces
        )
    except CovernetError as exc:
        part = exc.part if isinstance(exc, GeometryError) else "boundary"
        raise FleetFileError(f"{path}: mission.{part}: {exc}") from None


def _port(t: _Table, key: str, default: int) -> int:
    port = t.get(key, default, "int")
    if not 1 <= port <= 65535:
        t.fail(key, f"must be a UDP port 1..65535 (got {port})")
    return int(port)


def _signing_key(path: Path, data: dict[str, Any]) -> tuple[bytes | None, Path | None]:
    """``signing_key_file``: the key is read from its own file (relative to the fleet file)."""
    t = _Table(path, "vehicles", data)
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
    t = _Table(path, "vehicles", data)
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
        v = _Table(path, f"vehicles.vehicle[{k}]", entry)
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


def _world(path: Path, data: Any, dim: int) -> World:
    t = _Table(path, "world", data)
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
    h = _Table(path, "world.home", t.get("home", {}, "table"))
    lat = h.get("latitude_deg", -35.363261, "float")
    lon = h.get("longitude_deg", 149.165230, "float")
    alt = h.get("altitude_m", 584.0, "float")
    if not -90 <= lat <= 90:
        h.fail("latitude_deg", f"must lie in [-90, 90] (got {lat})")
    if not -180 <= lon <= 180:
        h.fail("longitude_deg", f"must lie in [-180, 180] (got {lon})")
    h.finish()
    t.finish()
    return World(spec, target_path, int(count), int(seed), Home(float(lat), float(lon), float(alt)))


def _zenoh(path: Path, data: Any) -> ZenohSettings:
    t = _Table(path, "zenoh", data)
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
    top = _Table(path, "fleet file", raw)
    fleet_t = _Table(path, "fleet", top.get("fleet", kind="table"))
    name = fleet_t.get("name", kind="str")
    if not NAME_RE.match(name):
        fleet_t.fail(
            "name", f"must be 1-64 letters, digits, '-' or '_' (it is a Zenoh key segment; got {name!r})"
        )
    fleet_t.finish()
    mission = _mission(path, top.get("mission", kind="table"))
    network = _network(path, mission)
    vehicles_table = top.get("vehicles", {}, "table")
    signing_key, signing_key_path = _signing_key(path, vehicles_table)
    vehicles = _vehicles(path, vehicles_table, network)
    world = _world(path, top.get("world", {}, "table"), mission.dim)
    zenoh = _zenoh(path, top.get("zenoh", {}, "table"))
    for key in sorted(set(raw) - top.used):
        raise FleetFileError(f"{path}: {key}: is not a known table")
    return Fleet(path, name, mission, network, vehicles, world, zenoh, raw, signing_key, signing_key_path)


def polygon_inradius(boundary: np.ndarray, core: np.ndarray) -> float:
    """Distance from the core to the nearest edge of a 2-D leading polygon, metres."""
    geometry.check_polygon(boundary, core)
    nxt = np.roll(boundary, -1, axis=0)
    edge = nxt - boundary
    rel = core - boundary
    return float(
        (np.abs(edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0]) / np.hypot(edge[:, 0], edge[:, 1])).min()
    )
