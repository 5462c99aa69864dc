"""Fleet files for the scaling tables: the default mission with another number of layers."""

from __future__ import annotations

import re
from pathlib import Path


def fleet_with_layers(base: Path, layers: int, out: Path) -> Path:
    """The fleet file ``base`` with ``layers`` follower layers (the same square, spawn grid and
    ports), for the scaling table."""
    text, count = re.subn(r"(?m)^layers\s*=\s*\d+", f"layers = {layers}", base.read_text(), count=1)
    if count != 1:
        raise SystemExit(f"bench: no 'layers = N' line in {base}")
    # a CSV of targets is named relative to the fleet file, which now lives elsewhere
    text = re.sub(
        r'(?m)^(targets\s*=\s*")([^"/][^"]*\.csv)"',
        lambda m: f'{m.group(1)}{base.parent / m.group(2)}"',
        text,
    )
    out.write_text(text)
    return out
