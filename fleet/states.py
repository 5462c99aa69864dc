"""The named states every program shares: a bridge's status, the mission's phase, the gcs's
bring-up stages and ArduCopter's flight modes. Each is a ``StrEnum`` (or ``IntEnum``), so it
travels and compares as the plain string (number) the wire and the logs carry."""

from __future__ import annotations

from enum import IntEnum, StrEnum

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from covernet.states import ZoneState

__all__ = [
    "BridgeStatus",
    "BringupStage",
    "CopterMode",
    "MissionPhase",
    "ZoneState",
    "mode_name",
]


class BridgeStatus(StrEnum):
    """What a bridge reports in its state and coverage messages."""

    NO_MISSION = "no-mission"
    STANDBY = "standby"
    ACTIVE = "active"
    HOLD = "hold"
    #: holding while no ground station is alive (the fleet file's ``on_gcs_loss = "hold"``)
    GCS_LOST = "gcs-lost"
    LINK_LOST = "link-lost"
    STOPPED = "stopped"


#: A neighbour in one of these states flies a mission: its state is usable by the law, and a
#: restarted gcs that hears it takes the fleet over.
FLYING_STATUSES = frozenset(
    {BridgeStatus.STANDBY, BridgeStatus.ACTIVE, BridgeStatus.HOLD, BridgeStatus.GCS_LOST}
)
#: Bridges in these states run the law (or would, with a ground station).
COVERING_STATUSES = frozenset({BridgeStatus.ACTIVE, BridgeStatus.GCS_LOST})


class MissionPhase(StrEnum):
    """The fleet's phase, as the mission carries it."""

    STANDBY = "standby"  # fly nothing
    COVERAGE = "coverage"  # run the law
    HOLD = "hold"  # hold the last setpoint
    LAND = "land"  # stop streaming; the gcs commands the vehicles
    RTL = "rtl"


class BringupStage(StrEnum):
    """The gcs's bring-up stages, in order."""

    PROBE = "probe"
    LINKS = "links"
    GUIDED = "guided"
    ARM = "arm"
    TAKEOFF = "takeoff"
    COVERAGE = "coverage"


class CopterMode(IntEnum):
    """The ArduCopter custom modes the sitl flies and the gcs commands (pymavlink's numbers)."""

    STABILIZE = mavlink2.COPTER_MODE_STABILIZE
    ALT_HOLD = mavlink2.COPTER_MODE_ALT_HOLD
    AUTO = mavlink2.COPTER_MODE_AUTO
    GUIDED = mavlink2.COPTER_MODE_GUIDED
    LOITER = mavlink2.COPTER_MODE_LOITER
    RTL = mavlink2.COPTER_MODE_RTL
    LAND = mavlink2.COPTER_MODE_LAND
    BRAKE = mavlink2.COPTER_MODE_BRAKE


def mode_name(mode: int) -> str:
    """ArduCopter's name of a custom mode number (the number itself when unknown)."""
    entry = mavlink2.enums["COPTER_MODE"].get(mode)
    if entry is None or entry.name.endswith("ENUM_END"):
        return str(mode)
    return entry.name.removeprefix("COPTER_MODE_")
