"""The vehicles' parameters: a small ArduCopter-named set that the behaviour actually reads.

Values are kept per vehicle in arrays, so the vectorized autopilot reads them without a loop.
Names, units and defaults follow ArduCopter 4.x except where noted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from covernet.shaping import VEHICLE

#: Centimetres in a metre (ArduPilot's WPNAV_* are in cm/s and cm/s²).
_CM = 100.0


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (at most 16 characters), default, range, MAVLink type, meaning."""

    name: str
    default: float
    minimum: float
    maximum: float
    kind: int
    doc: str

    @property
    def integer(self) -> bool:
        return self.kind != mavlink2.MAV_PARAM_TYPE_REAL32


_I8 = mavlink2.MAV_PARAM_TYPE_INT8
_I16 = mavlink2.MAV_PARAM_TYPE_INT16
_I32 = mavlink2.MAV_PARAM_TYPE_INT32
_F = mavlink2.MAV_PARAM_TYPE_REAL32

SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("SYSID_THISMAV", 1, 1, 255, _I16, "this vehicle's MAVLink system id (read-only here)"),
    ParamSpec("ARMING_CHECK", 1, 0, 1, _I32, "1: run pre-arm checks, 0: skip them"),
    ParamSpec("DISARM_DELAY", 10, 0, 127, _I8, "s: disarm after this long landed and armed (0: never)"),
    ParamSpec("GUID_TIMEOUT", 3, 0.1, 5, _F, "s: a guided setpoint older than this makes the vehicle hold"),
    ParamSpec("FS_GCS_ENABLE", 0, 0, 5, _I8, "GCS heartbeat loss: 0 off, 1 RTL, 5 LAND (others as 1)"),
    ParamSpec("FS_GCS_TIMEOUT", 5, 2, 120, _F, "s: GCS heartbeat silence that triggers the failsafe"),
    ParamSpec("FENCE_ENABLE", 1, 0, 1, _I8, "1: geofence on (ArduCopter's default is 0; on here)"),
    ParamSpec("FENCE_TYPE", 3, 0, 3, _I8, "bitmask: 1 maximum altitude, 2 circle around home"),
    ParamSpec("FENCE_ALT_MAX", 100, 10, 1000, _F, "m: maximum altitude above home"),
    ParamSpec("FENCE_RADIUS", 300, 30, 10000, _F, "m: circle around home"),
    ParamSpec(
        "FENCE_ACTION", 1, 0, 4, _I8, "on breach: 0 report, 1 RTL (LAND if close to home), 2 LAND, 4 BRAKE"
    ),
    ParamSpec("FENCE_MARGIN", 2, 1, 10, _F, "m: distance inside a fence at which RTL ends its climb"),
    ParamSpec(
        "WPNAV_SPEED",
        _CM * VEHICLE.speed_xy_m_s,
        20,
        2000,
        _F,
        "cm/s: horizontal speed of guided targets and RTL",
    ),
    ParamSpec(
        "WPNAV_SPEED_UP", _CM * VEHICLE.speed_up_m_s, 10, 1000, _F, "cm/s: climb speed (takeoff, RTL climb)"
    ),
    ParamSpec(
        "WPNAV_ACCEL",
        _CM * VEHICLE.accel_m_s2,
        0,
        2000,
        _F,
        "cm/s/s: guided target shaping (0: the raw target; ArduCopter's default 250)",
    ),
    ParamSpec(
        "WPNAV_SPEED_DN",
        _CM * VEHICLE.speed_dn_m_s,
        10,
        500,
        _F,
        "cm/s: descent speed above the final landing stage",
    ),
    ParamSpec("LAND_SPEED", 50, 30, 200, _F, "cm/s: final descent speed"),
    ParamSpec("LAND_ALT_LOW", 1000, 100, 10000, _F, "cm: below this the descent slows to LAND_SPEED"),
    ParamSpec("RTL_ALT", 1500, 200, 8000, _F, "cm: RTL climbs to at least this before returning"),
    ParamSpec("RTL_LOIT_TIME", 2000, 0, 60000, _I32, "ms: RTL hovers above home this long before landing"),
    ParamSpec("ANGLE_MAX", 4500, 1000, 8000, _I16, "cdeg: maximum tilt (ArduCopter's default is 3000)"),
    ParamSpec("BATT_CAPACITY", 5000, 100, 100000, _I32, "mAh"),
    ParamSpec("BATT_LOW_VOLT", 14.0, 0, 60, _F, "V: below this arming is refused"),
    ParamSpec("SIM_SPEEDUP", 1, 0.1, 100, _F, "the simulation's speed factor (read-only here)"),
    # fault injection, as ArduPilot SITL's SIM_* parameters: this vehicle's link only
    ParamSpec(
        "SIM_LINK_DROP",
        0,
        0,
        1000,
        _I16,
        "drop datagrams to and from the vehicle at random, one in k on average (0: none)",
    ),
    ParamSpec("SIM_LINK_DELAY", 0, 0, 2000, _F, "ms: delay every datagram to and from the vehicle"),
    ParamSpec(
        "SIM_LINK_MUTE", 0, 0, 600, _F, "s: the vehicle falls silent and deaf this long (back to 0 after)"
    ),
)

READ_ONLY = frozenset({"SYSID_THISMAV", "SIM_SPEEDUP"})
BY_NAME = {s.name: s for s in SPECS}
INDEX = {s.name: i for i, s in enumerate(SPECS)}


class ParamTable:
    """Every vehicle's parameter values.

    Args:
        n_vehicles: N.
        system_ids: ``(N,)`` each vehicle's system id (for ``SYSID_THISMAV``).
        speedup: the simulation speed factor (for ``SIM_SPEEDUP``).
    """

    def __init__(self, n_vehicles: int, system_ids: np.ndarray, speedup: float = 1.0) -> None:
        self.values = {s.name: np.full(n_vehicles, float(s.default)) for s in SPECS}
        self.values["SYSID_THISMAV"][:] = system_ids
        self.values["SIM_SPEEDUP"][:] = speedup

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[name]

    def value(self, vehicle: int, name: str) -> float:
        return float(self.values[name][vehicle])

    def set(self, vehicle: int, name: str, value: float) -> tuple[bool, str]:
        """Set one vehicle's parameter.

        Returns:
            Whether it was set, and why not: unknown name, read-only, not finite, out of range.
            An integer parameter is rounded to the nearest whole value.
        """
        spec = BY_NAME.get(name)
        if spec is None:
            return False, f"unknown parameter {name}"
        if name in READ_ONLY:
            return False, f"{name} is read-only"
        if not math.isfinite(value):
            return False, f"{name}: value is not finite"
        if spec.integer:
            value = float(round(value))
        if not spec.minimum <= value <= spec.maximum:
            return False, f"{name}: {value:g} is outside [{spec.minimum:g}, {spec.maximum:g}]"
        self.values[name][vehicle] = value
        return True, ""

    def param_value(self, vehicle: int, index: int) -> mavlink2.MAVLink_param_value_message:
        """The PARAM_VALUE message of one parameter of one vehicle."""
        spec = SPECS[index]
        return mavlink2.MAVLink_param_value_message(
            spec.name.encode(), self.value(vehicle, spec.name), spec.kind, len(SPECS), index
        )
