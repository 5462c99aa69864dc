"""Each vehicle's link counters: what it received, and what it dropped or refused."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class VehicleCounters:
    """What one vehicle received, and what it dropped or refused."""

    messages: int = 0
    commands: int = 0
    setpoints: int = 0
    foreign: int = 0
    refused: int = 0
    impaired: int = 0  # datagrams dropped by the SIM_LINK_* fault injection
    refusals: dict[str, int] = field(default_factory=dict)

    def refuse(self, why: str) -> None:
        """Count one refusal, in total and under ``why``."""
        self.refused += 1
        self.refusals[why] = self.refusals.get(why, 0) + 1
