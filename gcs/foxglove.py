"""The flight log's message shapes: JSON schemas (Foxglove's, ours, MAVLink's) and builders of
Foxglove's well-known messages.

Every channel of a log is JSON-encoded (message encoding ``json``) with a JSON schema (schema
encoding ``jsonschema``). Foxglove's schemas are vendored in ``gcs/schemas/foxglove`` (see its
README) and keep their exact names (``foxglove.SceneUpdate`` ...), so Foxglove opens a log with a
3-D view, a map and a log panel and no custom setup; ours are generated from the messages'
definitions (:mod:`fleet.schemas`);
``mavlink.<MESSAGE>`` schemas are derived from pymavlink's generated message classes.

Positions are in the map frame (x east, y north, z up, metres), the 3-D panel's root frame
``map``. Timestamps are the simulation clock, integer nanoseconds.
"""

from __future__ import annotations

import functools
import json
from importlib import resources
from typing import Any

from fleet import logmessages, schemas

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
ROOT_FRAME = "map"

SCENE_UPDATE = "foxglove.SceneUpdate"
FRAME_TRANSFORMS = "foxglove.FrameTransforms"
LOCATION_FIX = "foxglove.LocationFix"
LOG = "foxglove.Log"

FOXGLOVE_SCHEMAS = (SCENE_UPDATE, FRAME_TRANSFORMS, LOCATION_FIX, LOG)
COVERNET_SCHEMAS = (
    "covernet.Mission",
    "covernet.Plan",
    "covernet.Targets",
    "covernet.AgentState",
    "covernet.Coverage",
    "covernet.Event",
    "covernet.Tracking",
)

#: foxglove.Log levels.
LOG_INFO = 2
LOG_WARNING = 3
LOG_ERROR = 4

#: foxglove.LinePrimitive types.
LINE_STRIP = 0
LINE_LOOP = 1
LINE_LIST = 2

IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_ORIGIN = {"x": 0.0, "y": 0.0, "z": 0.0}
_FOREVER = {"sec": 0, "nsec": 0}

#: Colours (r, g, b, a in 0..1) by role, and for the plan and the targets.
ROLE_COLORS = {
    "boundary": (0.12, 0.47, 0.71, 1.0),
    "core": (0.58, 0.40, 0.74, 1.0),
    "follower": (1.0, 0.50, 0.05, 1.0),
}
SETPOINT_COLOR = (1.0, 0.85, 0.1, 0.9)
DESIRED_COLOR = (0.84, 0.15, 0.16, 0.55)
ZONE_COLOR = (0.12, 0.47, 0.71, 0.6)
DESIRED_ZONE_COLOR = (0.84, 0.15, 0.16, 0.35)
BOUNDARY_COLOR = (0.2, 0.2, 0.2, 1.0)


# ---------------------------------------------------------------------------------- schemas


@functools.cache
def schema_bytes(name: str) -> bytes:
    """The JSON schema of a named Foxglove or covernet schema, as stored in the log.

    Args:
        name: ``foxglove.SceneUpdate`` etc. or ``covernet.AgentState`` etc.

    Raises:
        KeyError: for a name that is neither.
    """
    family, _, short = name.partition(".")
    if family not in ("foxglove", "covernet") or name not in FOXGLOVE_SCHEMAS + COVERNET_SCHEMAS:
        raise KeyError(f"no vendored schema named {name!r}")
    if name in schemas.GENERATED_SCHEMAS:
        return schemas.json_schema(name)
    return (resources.files("gcs") / "schemas" / family / f"{short}.json").read_bytes()


_C_INTEGER = {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t", "uint64_t"}
_C_FLOAT = {"float", "double"}


def mavlink_schema(msg: Any) -> bytes:
    """A ``mavlink.<TYPE>`` JSON schema for the payload of :func:`mavlink_payload`, from the
    message's own field names, C types and array lengths (pymavlink's generated metadata)."""
    names = tuple(getattr(msg, "fieldnames", ()) or ())
    # array_lengths follows the wire order (ordered_fieldnames), fieldtypes the declared one
    wire = getattr(msg, "ordered_fieldnames", None) or names
    by_name = dict(zip(wire, getattr(msg, "array_lengths", ()) or (), strict=False))
    return _mavlink_schema_for(
        msg.get_type(),
        names,
        tuple(getattr(msg, "fieldtypes", ()) or ()),
        tuple(int(by_name.get(f, 0)) for f in names),
    )


@functools.cache
def _mavlink_schema_for(kind: str, names: tuple, types: tuple, lengths: tuple) -> bytes:
    fields: dict[str, Any] = {}
    typed = len(names) == len(types) and names
    for k, field in enumerate(names):
        if not typed:
            fields[field] = {}
            continue
        ctype = types[k]
        length = lengths[k] if k < len(lengths) else 0
        if ctype == "char":
            fields[field] = {"type": "string"}
            continue
        if ctype in _C_FLOAT:
            item: dict[str, Any] = {
                "type": ["number", "null"],
                "description": f"{ctype}; null for NaN or inf",
            }
        elif ctype in _C_INTEGER:
            item = {"type": "integer", "description": ctype}
        else:
            item = {}
        fields[field] = {"type": "array", "items": item, "maxItems": length} if length else item
    schema = {
        "title": f"mavlink.{kind}",
        "description": f"MAVLink 2 {kind}, decoded by pymavlink (fields as msg.to_dict()), with the link header.",
        "type": "object",
        "properties": {
            "agent_id": {"type": "integer", "minimum": 1, "description": "the vehicle's agent id"},
            "system_id": {"type": "integer", "minimum": 0, "maximum": 255},
            "component_id": {"type": "integer", "minimum": 0, "maximum": 255},
            "seq": {
                "type": "integer",
                "minimum": 0,
                "maximum": 255,
                "description": "the sender's sequence number",
            },
            "fields": {
                "type": "object",
                "properties": fields,
                "required": list(fields) if typed else [],
            },
        },
        "required": ["agent_id", "system_id", "component_id", "seq", "fields"],
    }
    return json.dumps(schema, indent=1).encode()


def mavlink_payload(agent_id: int, msg: Any) -> bytes:
    """A pymavlink message as the JSON of a ``mavlink.<TYPE>`` channel: the link header (system,
    component, sequence) and the fields of ``msg.to_dict()``; NaN and inf become null, byte
    strings of non-text fields become lists of integers."""
    try:
        header = (msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq())
    except (AttributeError, TypeError):
        header = (0, 0, 0)
    fields = msg.to_dict()
    fields.pop("mavpackettype", None)
    for key, value in fields.items():
        if isinstance(value, (bytes, bytearray)):
            fields[key] = list(value)
    # msgspec writes NaN and inf as null
    return logmessages.MavlinkRecord(int(agent_id), *(int(h) for h in header), fields).encode()


# --------------------------------------------------------------------------------- builders


def timestamp(t_ns: int) -> dict[str, int]:
    """``{"sec", "nsec"}`` of a non-negative time in nanoseconds."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def color(rgba: tuple[float, float, float, float]) -> dict[str, float]:
    return {"r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3]}


def vec3(p: Any) -> dict[str, float]:
    """``{"x", "y", "z"}`` of a 3-vector, rounded to 0.1 mm."""
    return {"x": round(float(p[0]), 4), "y": round(float(p[1]), 4), "z": round(float(p[2]), 4)}


def pose(p: Any) -> dict[str, Any]:
    return {"position": vec3(p), "orientation": IDENTITY}


def sphere(p: Any, size_m: float, rgba: tuple[float, float, float, float]) -> dict[str, Any]:
    """A ``foxglove.SpherePrimitive`` of diameter ``size_m`` centred at ``p`` (map frame)."""
    return {"pose": pose(p), "size": {"x": size_m, "y": size_m, "z": size_m}, "color": color(rgba)}


def cube(p: Any, size_m: float, rgba: tuple[float, float, float, float]) -> dict[str, Any]:
    """A ``foxglove.CubePrimitive`` of side ``size_m`` centred at ``p``."""
    return {"pose": pose(p), "size": {"x": size_m, "y": size_m, "z": size_m}, "color": color(rgba)}


def lines(
    kind: int, points: Any, rgba: tuple[float, float, float, float], thickness_px: float = 2.0, indices=()
) -> dict[str, Any]:
    """A ``foxglove.LinePrimitive`` (``LINE_STRIP``, ``LINE_LOOP`` or ``LINE_LIST``) through ``(P, 3)``
    points, optionally indexed, with a thickness in screen pixels."""
    return {
        "type": kind,
        "pose": {"position": _ORIGIN, "orientation": IDENTITY},
        "thickness": thickness_px,
        "scale_invariant": True,
        "points": [vec3(p) for p in points],
        "color": color(rgba),
        "colors": [],
        "indices": [int(i) for i in indices],
    }


def text(p: Any, label: str, font_px: float = 12.0) -> dict[str, Any]:
    """A ``foxglove.TextPrimitive`` facing the camera, ``font_px`` screen pixels high."""
    return {
        "pose": pose(p),
        "billboard": True,
        "font_size": font_px,
        "scale_invariant": True,
        "color": color((1.0, 1.0, 1.0, 1.0)),
        "text": label,
    }


def entity(
    t_ns: int,
    entity_id: str,
    *,
    spheres: list | None = None,
    cubes: list | None = None,
    line_list: list | None = None,
    texts: list | None = None,
    metadata: dict[str, str] | None = None,
    frame_id: str = ROOT_FRAME,
) -> dict[str, Any]:
    """A ``foxglove.SceneEntity`` that stays until it is replaced by an entity of the same id."""
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": _FOREVER,
        "frame_locked": False,
        "metadata": [{"key": k, "value": v} for k, v in (metadata or {}).items()],
        "arrows": [],
        "cubes": cubes or [],
        "spheres": spheres or [],
        "cylinders": [],
        "lines": line_list or [],
        "triangles": [],
        "texts": texts or [],
        "models": [],
    }


def scene_update(entities: list[dict[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` that adds or replaces ``entities``."""
    return {"deletions": [], "entities": entities}


def frame_transforms(t_ns: int, children: list[tuple[str, Any]], parent: str = ROOT_FRAME) -> dict[str, Any]:
    """A ``foxglove.FrameTransforms``: each child frame at a position in ``parent`` (identity
    rotation)."""
    ts = timestamp(t_ns)
    return {
        "transforms": [
            {
                "timestamp": ts,
                "parent_frame_id": parent,
                "child_frame_id": child,
                "translation": vec3(p),
                "rotation": IDENTITY,
            }
            for child, p in children
        ]
    }


_NO_COVARIANCE = [0.0] * 9


def location_fix(
    t_ns: int,
    frame_id: str,
    latitude_deg: float,
    longitude_deg: float,
    altitude_m: float,
    rgba: tuple[float, float, float, float] | None = None,
) -> dict[str, Any]:
    """A ``foxglove.LocationFix`` (WGS-84 degrees, altitude metres AMSL, covariance unknown)."""
    doc: dict[str, Any] = {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "latitude": round(float(latitude_deg), 9),
        "longitude": round(float(longitude_deg), 9),
        "altitude": round(float(altitude_m), 3),
        "position_covariance": _NO_COVARIANCE,
        "position_covariance_type": 0,
    }
    if rgba is not None:
        doc["color"] = color(rgba)
    return doc


def log_message(t_ns: int, level: int, message: str, name: str) -> dict[str, Any]:
    """A ``foxglove.Log`` line."""
    return {
        "timestamp": timestamp(t_ns),
        "level": level,
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    }


# ------------------------------------------------------------- fast paths (the 10 Hz scene)
#
# The fleet scene and the frame transforms are written ten times a second with a primitive per
# vehicle: they are formatted as text (millimetres) instead of built as dicts and dumped, which
# costs several times more for the same JSON. Rows must be finite.

_IDENTITY_JSON = '{"x":0,"y":0,"z":0,"w":1}'


def _color_json(rgba: tuple[float, float, float, float]) -> str:
    return f'{{"r":{rgba[0]:g},"g":{rgba[1]:g},"b":{rgba[2]:g},"a":{rgba[3]:g}}}'


def _xyz(p: Any) -> str:
    return f'{{"x":{p[0]:.3f},"y":{p[1]:.3f},"z":{p[2]:.3f}}}'


def primitives_json(points: Any, size_m: float, rgba: tuple[float, float, float, float]) -> str:
    """A JSON array of spheres or cubes (same fields) of side ``size_m`` at ``(P, 3)`` points."""
    tail = f',"orientation":{_IDENTITY_JSON}}},"size":{{"x":{size_m:g},"y":{size_m:g},"z":{size_m:g}}},"color":{_color_json(rgba)}}}'
    return "[" + ",".join(f'{{"pose":{{"position":{_xyz(p)}{tail}' for p in points) + "]"


def line_list_json(
    points: Any, indices: Any, rgba: tuple[float, float, float, float], thickness_px: float = 1.5
) -> str:
    """A JSON array holding one ``LINE_LIST`` through ``(P, 3)`` points joined by index pairs."""
    pts = ",".join(_xyz(p) for p in points)
    idx = ",".join(map(str, indices))
    return (
        f'[{{"type":{LINE_LIST},"pose":{{"position":{{"x":0,"y":0,"z":0}},"orientation":{_IDENTITY_JSON}}},'
        f'"thickness":{thickness_px:g},"scale_invariant":true,"points":[{pts}],"color":{_color_json(rgba)},'
        f'"colors":[],"indices":[{idx}]}}]'
    )


def entity_json(
    t_ns: int, entity_id: str, *, spheres: str = "[]", cubes: str = "[]", lines: str = "[]"
) -> str:
    """A ``foxglove.SceneEntity`` in the root frame as JSON text (ids are plain words)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return (
        f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"frame_id":"{ROOT_FRAME}","id":"{entity_id}",'
        f'"lifetime":{{"sec":0,"nsec":0}},"frame_locked":false,"metadata":[],"arrows":[],"cubes":{cubes},'
        f'"spheres":{spheres},"cylinders":[],"lines":{lines},"triangles":[],"texts":[],"models":[]}}'
    )


def scene_update_json(entities: list[str]) -> bytes:
    return ('{"deletions":[],"entities":[' + ",".join(entities) + "]}").encode()


def frame_transforms_json(t_ns: int, children: list[str], points: Any, parent: str = ROOT_FRAME) -> bytes:
    """A ``foxglove.FrameTransforms`` of child frames at ``(P, 3)`` points in ``parent``."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    head = f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"parent_frame_id":"{parent}","child_frame_id":"'
    body = ",".join(
        f'{head}{c}","translation":{_xyz(p)},"rotation":{_IDENTITY_JSON}}}'
        for c, p in zip(children, points, strict=True)
    )
    return ('{"transforms":[' + body + "]}").encode()


def dumps(doc: Any) -> bytes:
    """Compact JSON; refuses NaN (it is not JSON)."""
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()
