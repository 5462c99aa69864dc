"""Fault injection on each vehicle's link, as ArduPilot SITL's SIM_* parameters: random drops
(SIM_LINK_DROP, one datagram in k), a delay on every datagram (SIM_LINK_DELAY, ms) and a spell
of silence (SIM_LINK_MUTE, simulated seconds), in both directions. Times are the wall clock's
(``time.monotonic``), seconds.
"""

from __future__ import annotations

import heapq
import logging
import time
from collections.abc import Callable, Sequence

import numpy as np

from sitl.counters import VehicleCounters
from sitl.params import ParamTable

# one logger for the whole link, so the sitl's log reads the same whichever module writes it
log = logging.getLogger("sitl.server")


class LinkFaults:
    """The SIM_LINK_* faults of every vehicle, applied one datagram at a time.

    Args:
        params: the vehicles' parameters, read for every datagram.
        agent_ids: each vehicle's agent id, for the log.
        counters: each vehicle's counters, where a dropped datagram is counted.
    """

    def __init__(self, params: ParamTable, agent_ids: Sequence[int], counters: list[VehicleCounters]) -> None:
        n = len(agent_ids)
        self.params = params
        self.agent_ids = list(agent_ids)
        self.counters = counters
        # a vehicle muted until (wall monotonic), datagram counts, delayed datagrams
        self._mute_until = np.zeros(n)
        # random, not every k-th in turn: a fixed cycle can lock onto periodic traffic and drop
        # the same reply every time (seen with PARAM_VALUE); seeded, so a run repeats
        self._drop_rng = np.random.default_rng(20261213)
        self._delayed: list[tuple[float, int, int, bytes, tuple, bool]] = []
        self._delayed_seq = 0

    def take(self, v: int, data: bytes, addr: tuple, incoming: bool) -> bool:
        """Apply the vehicle's SIM_LINK_* faults to one datagram; True if it is taken (dropped,
        or held back to be delivered later)."""
        params = self.params
        now = time.monotonic()
        if self._mute_until[v] > 0.0:
            if now < self._mute_until[v]:
                self.counters[v].impaired += 1
                return True
            self._mute_until[v] = 0.0
            params.set(v, "SIM_LINK_MUTE", 0.0)
            log.info("vehicle %d: link back after SIM_LINK_MUTE", self.agent_ids[v])
        drop = int(params.value(v, "SIM_LINK_DROP"))
        if drop > 0:
            if self._drop_rng.random() * drop < 1.0:
                self.counters[v].impaired += 1
                return True
        delay_ms = params.value(v, "SIM_LINK_DELAY")
        if delay_ms > 0:
            self._delayed_seq += 1
            heapq.heappush(self._delayed, (now + delay_ms / 1e3, self._delayed_seq, v, data, addr, incoming))
            return True
        return False

    def next_release_s(self) -> float | None:
        """When the earliest held-back datagram is due (wall monotonic, s), None if none is held."""
        return self._delayed[0][0] if self._delayed else None

    def release(self, deliver: Callable[[int, bytes, tuple, bool], None]) -> None:
        """Hand every held-back datagram now due to ``deliver(v, data, addr, incoming)``."""
        now = time.monotonic()
        while self._delayed and self._delayed[0][0] <= now:
            _, _, v, data, addr, incoming = heapq.heappop(self._delayed)
            deliver(v, data, addr, incoming)

    def start_mute(self, v: int) -> None:
        """Silence vehicle ``v`` for its SIM_LINK_MUTE simulated seconds (none if it is 0)."""
        seconds = self.params.value(v, "SIM_LINK_MUTE")
        if seconds > 0:
            speedup = self.params.value(v, "SIM_SPEEDUP")
            self._mute_until[v] = time.monotonic() + seconds / speedup
            log.info("vehicle %d: SIM_LINK_MUTE: silent for %.1f s", self.agent_ids[v], seconds)
