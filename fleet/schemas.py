"""The JSON schemas of every typed message, generated from its one definition (the fleet's
Zenoh payloads in :mod:`fleet.codecs`, the log's own in :mod:`fleet.logmessages`, the fleet
file's tables in :mod:`fleet.fleetschema`): each flight log channel carries its message's
schema, and an editor can check a fleet file (parsed TOML) against ``covernet.FleetFile``."""

from __future__ import annotations

import json
from typing import Any

import msgspec

from fleet import codecs, fleetschema, logmessages

#: The messages whose JSON schema is generated from their definition, by schema name.
GENERATED_SCHEMAS: dict[str, Any] = {
    "covernet.Mission": codecs.MissionWire,
    "covernet.AgentState": codecs.AgentState,
    "covernet.Coverage": codecs.Coverage,
    "covernet.Plan": logmessages.PlanMessage,
    "covernet.Targets": logmessages.TargetsMessage,
    "covernet.Event": logmessages.Event,
    "covernet.Tracking": logmessages.Tracking,
    "covernet.FleetFile": fleetschema.FleetFileDoc,
}


def _inline_refs(node: Any, defs: dict[str, Any]) -> Any:
    if isinstance(node, dict):
        ref = node.get("$ref")
        if isinstance(ref, str) and ref.startswith("#/$defs/"):
            return _inline_refs(defs[ref.removeprefix("#/$defs/")], defs)
        return {k: _inline_refs(v, defs) for k, v in node.items()}
    if isinstance(node, list):
        return [_inline_refs(v, defs) for v in node]
    return node


def json_schema(name: str) -> bytes:
    """The JSON schema (draft 2020-12, self-contained: no ``$ref``) of the message named
    ``covernet.<Type>``.

    Raises:
        KeyError: for a name not in :data:`GENERATED_SCHEMAS`.
    """
    struct = GENERATED_SCHEMAS[name]
    doc = msgspec.json.schema(struct)
    defs = doc.get("$defs", {})
    schema = _inline_refs(defs[struct.__name__], defs)
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema, "title": name}
    return json.dumps(schema, indent=2).encode()
