"""``gcs log export``: one CSV file per channel of a flight log, its messages flattened."""

from __future__ import annotations

import csv
import json
import os
import re
from pathlib import Path
from typing import Any

from gcs.logread import LogScan


def flatten(doc: Any, prefix: str = "") -> dict[str, Any]:
    """Nested JSON to ``{"a.b.0": value}`` columns (lists by index)."""
    out: dict[str, Any] = {}
    stack: list[tuple[str, Any]] = [(prefix, doc)]
    while stack:
        key, value = stack.pop()
        if isinstance(value, dict):
            if not value and key:
                out[key] = ""
            for k, v in reversed(list(value.items())):
                stack.append((f"{key}.{k}" if key else str(k), v))
        elif isinstance(value, list):
            if not value and key:
                out[key] = ""
            for i in range(len(value) - 1, -1, -1):
                stack.append((f"{key}.{i}" if key else str(i), value[i]))
        else:
            out[key] = value
    return out


def csv_name(topic: str) -> str:
    """``/mavlink/rx/HEARTBEAT`` -> ``mavlink.rx.HEARTBEAT.csv``."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", ".", topic.strip("/")) or "root"
    return name + ".csv"


class _CsvSink:
    """One channel's CSV: columns from its first row; a later row with new columns makes the
    file be rewritten with the wider header at the end."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.handle = open(path, "w", newline="", encoding="utf-8")  # closed in close()
        self.columns: list[str] | None = None
        self.known: set[str] = set()
        self.widened = False
        self.writer = csv.writer(self.handle)
        self.rows = 0

    def write(self, row: dict[str, Any]) -> None:
        if self.columns is None:
            self.columns = list(row)
            self.known = set(self.columns)
            self.writer.writerow(self.columns)
        extra = [k for k in row if k not in self.known]
        if extra:
            self.columns.extend(extra)
            self.known.update(extra)
            self.widened = True
        self.writer.writerow([_cell(row.get(c, "")) for c in self.columns])
        self.rows += 1

    def close(self) -> None:
        self.handle.close()
        if not self.widened or self.columns is None:
            return
        tmp = self.path.with_suffix(".csv.tmp")
        with (
            open(self.path, newline="", encoding="utf-8") as src,
            open(tmp, "w", newline="", encoding="utf-8") as dst,
        ):
            reader = csv.reader(src)
            next(reader, None)
            w = csv.writer(dst)
            w.writerow(self.columns)
            width = len(self.columns)
            for r in reader:
                w.writerow(r + [""] * (width - len(r)))
        os.replace(tmp, self.path)


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return value


def export_csv(path: str | Path, out: Path, scene: bool = False, progress: bool = False) -> dict[str, int]:
    """One CSV per channel (``log_time_ns`` first, then the message's flattened fields; channels
    with a ``csv_rows`` metadata field get one row per element of that list). The ``/scene/*``
    channels (Foxglove drawings of data that other channels carry) only with ``scene``.

    Returns:
        Rows written per file name.
    """
    scan = LogScan(Path(path), progress=progress)
    scan.check()
    out.mkdir(parents=True, exist_ok=True)
    sinks: dict[int, _CsvSink | None] = {}
    rows_field: dict[int, str | None] = {}
    try:
        for entry in scan:
            sink = sinks.get(entry.channel_id, ...)
            if sink is ...:
                ch = scan.channels[entry.channel_id]
                skip = ch.topic.startswith("/scene/") and not scene
                sink = None if skip else _CsvSink(out / csv_name(ch.topic))
                sinks[entry.channel_id] = sink
                rows_field[entry.channel_id] = ch.metadata.get("csv_rows")
            if sink is None:
                continue
            try:
                doc = json.loads(entry.data)
            except (UnicodeDecodeError, json.JSONDecodeError):
                doc = {"raw": entry.data.hex()}
            split = rows_field[entry.channel_id]
            if split and isinstance(doc, dict) and isinstance(doc.get(split), list):
                items = doc.pop(split)
                common = flatten(doc)
                for item in items:
                    sink.write({"log_time_ns": entry.log_time_ns, **common, **flatten(item, split)})
            else:
                sink.write({"log_time_ns": entry.log_time_ns, **flatten(doc)})
    finally:
        for sink in sinks.values():
            if sink is not None:
                sink.close()
    return {s.path.name: s.rows for s in sinks.values() if s is not None}
