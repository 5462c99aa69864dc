"""Agent ids: as keys and payloads carry them, and id lists as operators type them (``6-57``,
``13,45,51`` or ``6,7,9-12``)."""

from __future__ import annotations

import argparse
import re

#: The largest agent id a key, a payload or an id list may name.
MAX_AGENT_ID = 10_000_000
_ID = re.compile(r"[1-9][0-9]{0,7}", re.ASCII)


def parse_agent_id(text: str) -> int | None:
    """The agent id that ``text`` spells in plain ASCII digits (1..``MAX_AGENT_ID``), else None.

    ``str.isdigit`` accepts "²" and 5,000-digit strings, on which ``int`` raises; this never
    raises."""
    if not isinstance(text, str) or not _ID.fullmatch(text):
        return None
    value = int(text)
    return value if value <= MAX_AGENT_ID else None


def parse_ids(text: str) -> list[int]:
    """The agent ids of ``text``, in order (an argparse type: a bad list is a usage error)."""
    ids: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, sep, hi = (p.strip() for p in part.partition("-"))
        a, b = parse_agent_id(lo), parse_agent_id(hi) if sep else parse_agent_id(lo)
        if a is None or b is None:
            raise argparse.ArgumentTypeError(
                f"not an id list: {text!r} (use 6-57 or 6,7,9-12; ids 1 to {MAX_AGENT_ID:,})"
            )
        if b < a:
            raise argparse.ArgumentTypeError(f"bad id range {part!r} (from the lower id to the higher)")
        if len(ids) + b - a + 1 > MAX_AGENT_ID:
            raise argparse.ArgumentTypeError(f"more than {MAX_AGENT_ID:,} ids")
        ids.extend(range(a, b + 1))
    if not ids:
        raise argparse.ArgumentTypeError("no agent ids")
    return ids


def ids_text(ids: list[int], shown: int = 12) -> str:
    """Agent ids for a log line, sorted: the first ``shown`` and how many more."""
    ids = sorted(set(ids))
    return ", ".join(map(str, ids[:shown])) + (f" and {len(ids) - shown} more" if len(ids) > shown else "")
