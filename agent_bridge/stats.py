"""What one bridge did, counted as it runs (:class:`BridgeStats`): setpoints sent of those due,
decisions, sensor queries, stale-neighbour holds, latencies.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class BridgeStats:
    """What the bridge did: setpoints sent of those due (ticks in coverage or hold with a live
    link; ``ticks_due`` counts those a starved process never ran), decisions, sensor queries,
    stale-neighbour holds, and the neighbour-state -> setpoint latencies (ms, wall clock, the
    newest neighbour state used)."""

    setpoints: int = 0
    due: int = 0
    first_due_wall: float | None = None
    last_due_wall: float | None = None
    #: ticks due from the first due to the last, at the tick rate of each moment
    ticks_due: float = 0.0
    decisions: int = 0
    queries: int = 0
    rejected_samples: int = 0
    stale_events: int = 0
    latency_ms: list[float] = field(default_factory=list)
    reaction_ms: list[float] = field(default_factory=list)
