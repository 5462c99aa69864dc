"""The fleet file's one definition (``fleet/fleetschema.py``): the files the repository ships and
its tests write decode and validate by the JSON schema generated from it, and a field spoiled in
any way is refused in one line that names that field."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import jsonschema
import msgspec
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from support import CUBE_FLEET, REPO, write_fleet

from covernet.separation import SeparationParams
from fleet.errors import FleetFileError
from fleet.fleetfile import load
from fleet.fleetschema import FleetFileDoc, SeparationTable
from fleet.schemas import json_schema

SCHEMA = json.loads(json_schema("covernet.FleetFile"))

RICH = """
[fleet]
name = "rich"
[mission]
boundary = [[-40.0, -40.0], [40.0, -40.0], [40.0, 40.0], [-40.0, 40.0]]
core = [5.0, 0.0]
layers = 1
poles = [[-1.5, 0.5], [-1.5, -0.5], -2, -3]
epsilon = 0.01
centroid = "count"
on_gcs_loss = "hold"
[mission.followers]
gains = [8, 24, 32, 16]
[mission.separation]
enabled = false
max_speed_m_s = 5.0
[vehicles]
spacing_m = 6.0
mavlink_port_stride = 2
[[vehicles.vehicle]]
id = 2
system_id = 40
port = 6000
host = "10.0.0.2"
spawn = [30.0, -30.0]
[world]
targets = "uniform"
count = 50
seed = 7
[world.home]
latitude_deg = 10.0
altitude_m = -3.5
[zenoh]
router = "udp/[::1]:7447"
"""

CUBE = CUBE_FLEET + "[mission.leaders]\npole = -2.0\n"


def _shipped_and_written(tmp: Path) -> dict[str, str]:
    """Every built-in fleet file, and those the tests write."""
    texts = {p.name: p.read_text() for p in sorted((REPO / "deploy").glob("*.toml"))}
    texts["write_fleet"] = write_fleet(tmp / "w.toml", 24000, layers=2, name="w").read_text()
    texts["rich"], texts["cube"] = RICH, CUBE
    return texts


def test_every_shipped_and_written_fleet_file_decodes_and_validates(tmp_path: Path) -> None:
    texts = _shipped_and_written(tmp_path)
    assert {"fleet.toml", "large-5-layers.toml", "large-6-layers.toml"} <= set(texts)
    for name, text in texts.items():
        raw = tomllib.loads(text)
        jsonschema.validate(raw, SCHEMA)
        msgspec.convert(raw, FleetFileDoc, strict=True)
        if not name.startswith("large"):  # the large ones take seconds to build
            path = tmp_path / f"{name}.toml"
            path.write_text(text)
            load(path)


def test_the_separation_table_is_separation_params_with_a_switch() -> None:
    table = {f.name: f.default for f in msgspec.structs.fields(SeparationTable)}
    params = {f.name: f.default for f in dataclasses.fields(SeparationParams)}
    assert table == {"enabled": True, **params}


SMALL = """
[fleet]
name = "t"
[mission]
boundary = [[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]]
core = [20.0, 20.0]
layers = 1
"""


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            "[mission.separation]\nmin_m = -1.0",
            "mission.separation.min_m: must be > 0 and <= 1000 m (got -1.0)",
        ),
        ("[[vehicles.vehicle]]\nid = 1\nhost = 3", "vehicles.vehicle[0].host: must be a string (got 3)"),
        (
            "[mission.leaders]\ngains = [1, 2]",
            "mission.leaders.gains: must be four numbers [k1, k2, k3, k4] (got [1, 2])",
        ),
        ("[world.home]\nlatitude_deg = 100", "world.home.latitude_deg: must lie in -90..90 deg (got 100)"),
        ("[world]\nseed = -1", "world.seed: must be a whole number in 0..2**63-1 (got -1)"),
        ('[mission.separation]\n"a\\nb" = 1', "mission.separation.'a\\nb': is not a known field"),
        (
            "core = [20.0, 20.0]|core = [20.0, 1e300]",
            "mission.core: coordinates must lie within 1e+06 m of the map's origin (got 1e+300 at [1])",
        ),
        (
            "layers = 1|layers = 11",
            "mission.layers: must lie in 1..10 (more layers would be over 10^5 agents per sector) (got 11)",
        ),
        ("layers = 1|", "mission.layers: is required"),
    ],
)
def test_a_field_error_reads_as_it_should(tmp_path: Path, change: str, message: str) -> None:
    """``<file>: <table>.<key>: <what is wrong> (got <value>)``, the value shown short."""
    old, bar, new = change.partition("|")
    text = SMALL.replace(old, new) if bar else SMALL + change + "\n"
    path = tmp_path / "f.toml"
    path.write_text(text)
    with pytest.raises(FleetFileError) as info:
        load(path)
    assert str(info.value) == f"{path}: {message}"


# --- one field spoiled: the error names it -------------------------------------------------------

_BASES = [
    tomllib.loads((REPO / "deploy" / "fleet.toml").read_text()),
    tomllib.loads(RICH),
    tomllib.loads(CUBE),
]
_EXTREMES = [1e300, -1e300, math.inf, -math.inf, math.nan, -1, 0, 0.5, 1e-300, 2**70, -(2**70)]
_GEOMETRY = {"mission.boundary", "mission.core"}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, (int, float, str)):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


def _toml(doc: dict[str, Any], prefix: str = "") -> str:
    """``doc`` as TOML: its plain keys, then its tables and arrays of tables."""
    tables = [(k, v) for k, v in doc.items() if isinstance(v, dict) or (v and _all_tables(v))]
    text = "".join(f"{json.dumps(k)} = {_toml_value(v)}\n" for k, v in doc.items() if (k, v) not in tables)
    for k, v in tables:
        name = prefix + json.dumps(k)
        for item in [v] if isinstance(v, dict) else v:
            text += (f"[{name}]\n" if isinstance(v, dict) else f"[[{name}]]\n") + _toml(item, name + ".")
    return text


def _all_tables(v: Any) -> bool:
    return isinstance(v, list) and all(isinstance(x, dict) for x in v)


def _locations(node: Any, steps: tuple[str | int, ...] = ()) -> list[tuple[str | int, ...]]:
    """Every key, table and list item of a parsed fleet file, as steps from its top."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    out = []
    for k, v in items:
        out.append((*steps, k))
        out += _locations(v, (*steps, k))
    return out


def _name(doc: dict[str, Any], steps: tuple[str | int, ...]) -> str:
    """The dotted name an error at ``steps`` gives: indices into arrays of tables kept, those
    into lists of values dropped (the list is the field)."""
    name, node = "", doc
    for s in steps:
        if isinstance(s, str):
            name = f"{name}.{s}" if name else s
        elif isinstance(node[s], dict):
            name += f"[{s}]"
        else:
            return name
        node = node[s]
    return name


def _wrong_kind(value: Any) -> Any:
    if isinstance(value, bool):
        return "yes"
    if isinstance(value, (int, float)):
        return "ten"
    if isinstance(value, str):
        return 10
    if isinstance(value, list):
        return {"x": 1}
    return 3


def _at(doc: Any, steps: tuple[str | int, ...]) -> Any:
    for s in steps:
        doc = doc[s]
    return doc


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(base=st.sampled_from(range(len(_BASES))), data=st.data())
def test_every_field_spoiled_alone_is_refused_in_one_line_naming_it(base: int, data: st.DataObject) -> None:
    """A value of the wrong kind, an unknown key or a missing required one: the error names
    exactly that field, and the JSON schema refuses the file too. An extreme number: the file
    loads, or the error names the field, a table holding it (a rule across its fields) or, for
    the polytope, the other half of the geometry."""
    doc = copy.deepcopy(_BASES[base])
    spots = _locations(doc)
    steps = data.draw(st.sampled_from([(), *spots]))
    value = _at(doc, steps)
    kinds = ["unknown"] if isinstance(value, dict) else []
    kinds += ["kind"] if steps else []
    kinds += ["missing"] if steps and isinstance(steps[-1], str) else []
    kinds += ["extreme"] if isinstance(value, (int, float)) and not isinstance(value, bool) else []
    kind = data.draw(st.sampled_from(kinds))
    event(kind)
    name = _name(doc, steps)
    if kind == "unknown":
        value["colour"] = 1
        name = f"{name}.colour" if name else "colour"
    elif kind == "missing":
        del _at(doc, steps[:-1])[steps[-1]]
    else:
        _at(doc, steps[:-1])[steps[-1]] = (
            _wrong_kind(value) if kind == "kind" else data.draw(st.sampled_from(_EXTREMES))
        )
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fleet.toml"
        path.write_text(_toml(doc))
        try:
            load(path)
        except FleetFileError as exc:
            message = str(exc)
            assert "\n" not in message and message.startswith(f"{path}: "), message
            field = message.removeprefix(f"{path}: ").split(": ", 1)[0]
        else:
            assert kind in ("missing", "extreme"), (kind, name)  # an optional key, a number in range
            event("loaded")
            return
    if kind in ("unknown", "kind", "missing"):
        assert field == name, (kind, name, message)
        if kind != "missing":
            with pytest.raises(jsonschema.ValidationError):
                jsonschema.validate(doc, SCHEMA)
    else:
        ancestors = {name[:i] for i in range(len(name)) if name[i] in ".["}
        assert field == name or field in ancestors or {field, name} <= _GEOMETRY, (name, message)
