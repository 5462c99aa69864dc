"""Names of the method's states that travel in the fleet's reports (no heavy imports: the
message layer uses them)."""

from __future__ import annotations

from enum import StrEnum


class ZoneState(StrEnum):
    """A follower's zone as its coverage reports name it (``LEADER``: a leader has no zone;
    ``NONE``: no decision yet)."""

    NONE = ""
    OK = "ok"
    REGENERATED = "regenerated"
    DEGENERATE = "degenerate"
    EMPTY = "empty"
    LEADER = "leader"
