"""The simulation's pace as a vehicle's own clock shows it: simulated seconds per wall second.

A simulator asked for a speed factor falls behind it when the machine is short of CPU (the sitl
drops its backlog rather than run in a burst). Whatever turns wall seconds into simulated ones
on a companion computer (the ages of readings, timeouts) uses the pace measured here from the
vehicle's ``time_boot_ms``, not the factor asked for; the bridges' tick uses it rounded up to a
:func:`pace_level`, so that a lagging simulator is not starved further by decisions it cannot
use, while the fleet still decides at least ``setpoint_rate_hz`` times per simulated second.
"""

from __future__ import annotations

import math
from collections import deque

#: Wall seconds of samples a pace is measured over, and the least span that gives one.
WINDOW_S = 20.0
MIN_SPAN_S = 2.0
#: Samples closer together than this (wall seconds) are not kept (a vehicle sends 20 a second).
SAMPLE_EVERY_S = 0.25
#: Tick levels: the asked factor times LEVEL_RATIO ** -k. The tick never runs slower than the
#: simulation (the fleet decides at least ``setpoint_rate_hz`` times per simulated second; a
#: slower decision rate would loosen the control loop): it moves down a level only once the
#: measured pace is below LEVEL_DOWN of the slower level, and back up once the pace passes
#: LEVEL_UP of its own. In between it stays, so that every process watching the same simulator
#: picks the same level and their ticks stay in phase (the band is wide because the pace answers
#: the level: ticking slower frees CPU for the simulator).
LEVEL_RATIO = math.sqrt(2.0)
LEVEL_DOWN = 0.9
LEVEL_UP = 0.95
#: The slowest level (the asked factor / 2 ** 7).
MAX_LEVEL = 14


class SimPace:
    """One vehicle's clock against the wall clock.

    Args:
        asked: the speed factor the simulator was asked for (the mission's ``time_scale``);
            the pace until one is measured, and its upper bound.
    """

    def __init__(self, asked: float) -> None:
        self.asked = asked
        self._samples: deque[tuple[float, float]] = deque()

    def observe(self, sim_s: float, wall_s: float) -> None:
        """A vehicle time stamp ``sim_s`` (seconds since its boot) received at ``wall_s``."""
        samples = self._samples
        if samples and sim_s < samples[-1][1]:
            samples.clear()  # the vehicle rebooted: its clock started again
        if samples and wall_s - samples[-1][0] < SAMPLE_EVERY_S:
            return
        samples.append((wall_s, sim_s))
        while wall_s - samples[0][0] > WINDOW_S:
            samples.popleft()

    def measured(self) -> float | None:
        """Simulated seconds per wall second over the last WINDOW_S (None: too few samples)."""
        samples = self._samples
        if len(samples) < 2:
            return None
        (w0, s0), (w1, s1) = samples[0], samples[-1]
        if w1 - w0 < MIN_SPAN_S:
            return None
        return (s1 - s0) / (w1 - w0)

    def rate(self) -> float:
        """The pace to convert with: the measured one, at most the asked factor (the asked
        factor while none is measured), and never below the slowest level."""
        m = self.measured()
        if m is None:
            return self.asked
        return min(max(m, level_scale(self.asked, MAX_LEVEL)), self.asked)


def level_scale(asked: float, level: int) -> float:
    """The speed factor of tick level ``level`` (0: the asked factor)."""
    return asked * LEVEL_RATIO**-level


def pace_level(asked: float, measured: float | None, level: int) -> int:
    """The tick level to use next, from the current ``level`` and the ``measured`` pace
    (None: keep the level)."""
    if measured is None:
        return level
    while level < MAX_LEVEL and measured < LEVEL_DOWN * level_scale(asked, level + 1):
        level += 1
    while level > 0 and measured > LEVEL_UP * level_scale(asked, level):
        level -= 1
    return level


#: A heartbeat goes at least this often (wall seconds), however slow the simulation: the sitl
#: forgets a client silent for a minute (sitl.server.CLIENT_EXPIRY_S).
HEARTBEAT_MAX_WALL_S = 10.0


def heartbeat_period_wall_s(pace: float) -> float:
    """Wall seconds between a client's 1 Hz heartbeats at simulation pace ``pace``: one
    simulated second (one wall second at real time or faster), at most HEARTBEAT_MAX_WALL_S.
    At 0.03x real time, 1 Hz of wall time would be 33 heartbeats per simulated second from
    every client, a tenth of the sitl's CPU on a 1,461-vehicle fleet."""
    return min(1.0 / min(pace, 1.0), HEARTBEAT_MAX_WALL_S)
