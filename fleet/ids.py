"""Agent id lists as operators type them: ``6-57``, ``13,45,51`` or ``6,7,9-12``."""

from __future__ import annotations

import argparse


def parse_ids(text: str) -> list[int]:
    """The agent ids of ``text``, in order (an argparse type: a bad list is a usage error)."""
    ids: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise argparse.ArgumentTypeError(f"not an id list: {text!r} (use 6-57 or 6,7,9-12)")
        a, b = int(lo), int(hi) if sep else int(lo)
        if a < 1 or b < a:
            raise argparse.ArgumentTypeError(f"bad id range {part!r} (agent ids start at 1)")
        ids.extend(range(a, b + 1))
    if not ids:
        raise argparse.ArgumentTypeError("no agent ids")
    return ids
