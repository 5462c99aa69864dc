"""The live check of the vehicles' braking: the gcs asks every vehicle for ``WPNAV_ACCEL`` and,
once each answered or the wait is over, reports which brake softer than the mission's
separation counts on (the judgement itself is :mod:`gcs.braking`'s).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from covernet.separation import SeparationParams
from gcs.braking import ANSWER_WAIT_S, BRAKING_PARAM, braking_report, braking_warnings
from gcs.vehicles import VehicleLinks


class BrakingCheck:
    """Asks the vehicles for their braking and reports it once.

    Args:
        vehicles: the vehicles' links (their views hold the parameters they answered).
        time_scale: simulated seconds per wall second (a slower fleet is waited for longer).
        event: ``event(kind, text)``, the ground station's event log (the warnings go there).
    """

    def __init__(self, vehicles: VehicleLinks, time_scale: float, event: Callable[[str, str], None]) -> None:
        self.vehicles = vehicles
        self.time_scale = time_scale
        self.event = event
        #: the vehicles' braking against the separation's (:func:`gcs.braking.braking_report`),
        #: once every vehicle answered or ANSWER_WAIT_S passed; None until then
        self.report: dict | None = None
        self._asked_at = -math.inf
        self._first_ask: float | None = None

    def step(self, now: float, sep: SeparationParams | None) -> None:
        """Ask the live vehicles for ``WPNAV_ACCEL`` (once a second until each answered) and,
        when all did or ``ANSWER_WAIT_S`` passed, say plainly which brake softer than the
        separation counts on.

        Args:
            now: wall time, s (``time.time()``).
            sep: the mission's separation (None: nothing to check).
        """
        if self.report is not None or sep is None:
            return
        views = self.vehicles.views
        missing = [k for k, v in enumerate(views) if BRAKING_PARAM not in v.params]
        if self._first_ask is None:
            if not any(v.alive(now) for v in views):
                return
            self._first_ask = now
        waited = now - self._first_ask > ANSWER_WAIT_S / min(self.time_scale, 1.0)
        if missing and not waited:
            if now - self._asked_at >= 1.0:
                self._asked_at = now
                for k in missing:
                    if views[k].alive(now):
                        self.vehicles.request_param(k, BRAKING_PARAM)
            return
        self.report = braking_report(sep.brake_m_s2, {v.agent_id: v.params.get(BRAKING_PARAM) for v in views})
        for line in braking_warnings(self.report):
            self.event("separation", f"WARNING: {line}")
        if self.report["ok"]:
            self.event(
                "separation",
                f"every vehicle brakes at {BRAKING_PARAM} >= brake_m_s2 {sep.brake_m_s2:g} m/s², as the separation counts on",
            )
