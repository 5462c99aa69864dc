"""Whether the vehicles brake as hard as the mission's separation counts on.

The separation (:mod:`covernet.separation`) keeps its distance only if every vehicle brakes at
``brake_m_s2`` or harder. An ArduCopter shapes its position target at ``WPNAV_ACCEL`` (cm/s²),
so the gcs reads that parameter from every vehicle and says plainly which ones fall short.
"""

from __future__ import annotations

from fleet.ids import ids_text

#: The autopilot parameter that bounds the shaped target's acceleration, cm/s².
BRAKING_PARAM = "WPNAV_ACCEL"
#: How long the gcs waits for every vehicle's answer before it reports the silent ones, wall
#: seconds (at real time; longer for a fleet simulated slower).
ANSWER_WAIT_S = 10.0


def braking_report(brake_m_s2: float, accel_cm_s2: dict[int, float | None]) -> dict:
    """The check of each vehicle's ``WPNAV_ACCEL`` against the mission's ``brake_m_s2``.

    Args:
        brake_m_s2: the deceleration the mission's separation counts on, m/s².
        accel_cm_s2: by agent id, the vehicle's ``WPNAV_ACCEL`` in cm/s² (None: no answer).

    Returns:
        ``{"param", "brake_m_s2", "checked", "under": {agent: m/s²}, "unknown": [agents],
        "ok"}``: ``ok`` is true only when every vehicle answered and none is under.
    """
    under = {
        a: round(v / 100.0, 3)
        for a, v in sorted(accel_cm_s2.items())
        if v is not None and v / 100.0 < brake_m_s2 - 1e-9
    }
    unknown = sorted(a for a, v in accel_cm_s2.items() if v is None)
    return {
        "param": BRAKING_PARAM,
        "brake_m_s2": brake_m_s2,
        "checked": len(accel_cm_s2) - len(unknown),
        "under": under,
        "unknown": unknown,
        "ok": not under and not unknown,
    }


def braking_warnings(report: dict) -> list[str]:
    """One line per shortfall in ``report`` (:func:`braking_report`); none when it is ok."""
    lines = []
    if report["under"]:
        values = sorted(set(report["under"].values()))
        lines.append(
            f"{len(report['under'])} vehicle(s) brake softer than the separation counts on "
            f"({report['param']} {', '.join(f'{v:g}' for v in values)} m/s² < brake_m_s2 "
            f"{report['brake_m_s2']:g}): agents {ids_text(list(report['under']))}; the separation's "
            "distance is not guaranteed for them (lower [mission.separation] brake_m_s2, or raise "
            f"{report['param']})"
        )
    if report["unknown"]:
        lines.append(
            f"{len(report['unknown'])} vehicle(s) did not report {report['param']}: agents "
            f"{ids_text(report['unknown'])}; their braking is unchecked"
        )
    return lines
