"""``gcs simulate --foxglove``: the dry run streamed to a live view tick by tick as it is
computed, paced at ``--speed``, through the flight recorder's own writes
(:class:`gcs.dryrunlog.DryRunWriter`), so a viewer sees exactly what ``--record`` would hold.

The stream waits for a viewer to subscribe before the first tick, then computes and sends each
tick, sleeping where the computation runs ahead of ``--speed``. When the run is over the view
stays up until Ctrl-C, so the viewer can look at the end state.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

import numpy as np

from covernet.planning import Plan
from covernet.simulate import Flight
from covernet.targets import Targets
from fleet.fleetfile import Fleet
from gcs.console import on_signals
from gcs.dryrunlog import DryRunWriter
from gcs.liveview import FIRST_VIEWER_GRACE_S, LiveView, LiveViewError, open_live_view
from gcs.recorder import FlightRecorder


class DryRunStream:
    """A dry run's ticks to a live view, paced at ``speed`` simulated seconds per wall second."""

    def __init__(self, view: LiveView, fleet: Fleet, plan: Plan, targets: Targets, speed: float) -> None:
        self.view = view
        self.speed = float(speed)
        self._rec = FlightRecorder(None, fleet, source="simulate", live=view)
        self._out = DryRunWriter(self._rec, fleet, fleet.mission.setpoint_rate_hz)
        self._plan, self._targets = plan, targets
        self._started: float | None = None
        self.ticks = 0

    def wait_for_viewer(self, stop: threading.Event) -> bool:
        """Block until a viewer subscribes (True) or ``stop`` is set (False)."""
        while not stop.is_set():
            if self.view.stats()["subscriptions"] > 0:
                stop.wait(FIRST_VIEWER_GRACE_S)
                return not stop.is_set()
            stop.wait(0.1)
        return False

    def tick(
        self,
        k: int,
        t_s: float,
        positions: np.ndarray,
        setpoints: np.ndarray,
        weights: np.ndarray,
        counts: np.ndarray,
        states: np.ndarray,
    ) -> None:
        """``covernet.simulate.simulate``'s ``on_tick``: send tick ``k``, paced."""
        if self._started is None:
            self._started = time.monotonic()
            self._out.start(self._plan, self._targets)
        ahead_s = t_s / self.speed - (time.monotonic() - self._started)
        if ahead_s > 0:
            time.sleep(ahead_s)
        self._out.tick(t_s, time.time(), positions, setpoints, weights, counts, states)
        self.ticks += 1

    def end(self, flight: Flight) -> None:
        """The ``flight-end`` event."""
        t_end = float(flight.t_s[-1]) if len(flight.t_s) else 0.0
        self._out.end(t_end, flight.wall_s)

    def serve_until_interrupted(self) -> None:
        """Keep the view up for the viewers until Ctrl-C or SIGTERM, then stop it."""
        stop = threading.Event()
        on_signals(stop.set)
        print(
            "gcs simulate: the dry run is streamed; the view stays up until Ctrl-C",
            file=sys.stderr,
            flush=True,
        )
        try:
            while not stop.wait(0.5):
                pass
        finally:
            self.close()

    def close(self) -> None:
        self._rec.close()
        self.view.close()


def open_stream(args: argparse.Namespace, fleet: Fleet, plan: Plan, targets: Targets) -> DryRunStream:
    """The stream ``--foxglove`` asks for, once a viewer is there.

    Raises:
        LiveViewError: the view cannot be served.
        KeyboardInterrupt: Ctrl-C while waiting for a viewer.
    """
    view = open_live_view(
        args, name=f"covernet dry run {fleet.name}", prog="gcs simulate", optional_default=False
    )
    if view is None:
        raise LiveViewError("--foxglove off: nothing to stream")
    stream = DryRunStream(view, fleet, plan, targets, args.speed)
    stop = threading.Event()
    on_signals(stop.set)
    print(
        f"gcs simulate: waiting for a viewer on {view.url}; the dry run starts when one subscribes",
        file=sys.stderr,
        flush=True,
    )
    viewer = stream.wait_for_viewer(stop)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # Ctrl-C stops the run itself again
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if not viewer:
        stream.close()
        raise KeyboardInterrupt
    return stream
