"""Fleet files for the scaling tables: the default mission with another number of layers."""

from __future__ import annotations

import re
from pathlib import Path


def fleet_with_layers(base: Path, layers: int, out: Path, port_stride: int | None = None) -> Path:
    """The fleet file ``base`` with ``layers`` follower layers (the same square, spawn grid and
    ports, or the ports ``port_stride`` apart: 13,125 vehicles 10 apart do not fit under 65535),
    for the scaling table."""
    text, count = re.subn(r"(?m)^layers\s*=\s*\d+", f"layers = {layers}", base.read_text(), count=1)
    if count != 1:
        raise SystemExit(f"bench: no 'layers = N' line in {base}")
    if port_stride is not None:
        text, count = re.subn(
            r"(?m)^mavlink_port_stride\s*=\s*\d+", f"mavlink_port_stride = {port_stride}", text, count=1
        )
        if count != 1:
            raise SystemExit(f"bench: no 'mavlink_port_stride = N' line in {base}")
    # a CSV of targets is named relative to the fleet file, which now lives elsewhere
    text = re.sub(
        r'(?m)^(targets\s*=\s*")([^"/][^"]*\.csv)"',
        lambda m: f'{m.group(1)}{base.parent / m.group(2)}"',
        text,
    )
    out.write_text(text)
    return out
