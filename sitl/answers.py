"""What a vehicle answers a command: its MAV_RESULT and an optional STATUSTEXT line."""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink2.MAV_RESULT_DENIED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
FAILED = mavlink2.MAV_RESULT_FAILED


@dataclass(frozen=True)
class Answer:
    """The outcome of one command: a MAV_RESULT and a STATUSTEXT line (empty: none)."""

    result: int
    text: str = ""
    severity: int = mavlink2.MAV_SEVERITY_INFO
