"""The JSON schemas of the documents the commands write (``gcs plan``, ``gcs simulate``, ``gcs
up``, ``gcs log summary``), generated from their one definition (:mod:`fleet.documents`,
:mod:`fleet.flightdocuments`), never written by hand; beside :mod:`fleet.schemas`, the schemas
of the messages.

``python -m fleet.documentschemas DIR`` writes each as ``DIR/<format>.schema.json``
(``covernet.plan-1.schema.json``, ...).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import msgspec

from fleet import documents, flightdocuments

#: The documents the commands write, by their ``format``.
DOCUMENT_SCHEMAS: dict[str, Any] = {
    documents.PLAN_FORMAT: documents.PlanDocument,
    documents.SIMULATE_FORMAT: documents.SimulateDocument,
    flightdocuments.UP_FORMAT: flightdocuments.UpDocument,
    flightdocuments.LOGSUMMARY_FORMAT: flightdocuments.SummaryDocument,
}


def document_schema(format_name: str) -> bytes:
    """The JSON schema (draft 2020-12) of the document whose ``format`` is ``format_name``
    (``covernet.plan/1``, ...): the document's object, its sections under ``$defs`` by their
    Struct's name.

    Raises:
        KeyError: for a format not in :data:`DOCUMENT_SCHEMAS`.
    """
    struct = DOCUMENT_SCHEMAS[format_name]
    generated = msgspec.json.schema(struct)
    defs = generated.get("$defs", {})
    top = defs.pop(struct.__name__)
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", **top, "title": format_name}
    schema["$defs"] = defs
    return json.dumps(schema, indent=2).encode() + b"\n"


def schema_file_name(format_name: str) -> str:
    """``covernet.plan/1`` -> ``covernet.plan-1.schema.json``."""
    return f"{format_name.replace('/', '-')}.schema.json"


def write_schemas(out: Path) -> list[Path]:
    """Every document's schema as a file in ``out``; returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name in DOCUMENT_SCHEMAS:
        path = out / schema_file_name(name)
        path.write_bytes(document_schema(name))
        written.append(path)
    return written


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m fleet.documentschemas DIR")
    for written in write_schemas(Path(sys.argv[1])):
        print(written)
