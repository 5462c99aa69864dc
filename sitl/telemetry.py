"""Telemetry streams: which message each vehicle sends when, and how each is built.

Intervals are per vehicle and per message, set by SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM
(ArduPilot's stream groups) and answered once by MAV_CMD_REQUEST_MESSAGE.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

M = mavlink2

#: Streamed messages and their default rates, Hz (0: only on request).
DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 4.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 4.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 2.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 2.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.0,
}
STREAMED = tuple(DEFAULT_RATES_HZ)
COLUMN = {msg_id: k for k, msg_id in enumerate(STREAMED)}

#: Messages that MAV_CMD_REQUEST_MESSAGE can ask for besides the streamed ones.
ON_REQUEST = (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)

#: REQUEST_DATA_STREAM groups, as ArduPilot maps them.
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    ),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (
        M.MAVLINK_MSG_ID_SYSTEM_TIME,
        M.MAVLINK_MSG_ID_BATTERY_STATUS,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
}
DATA_STREAMS[M.MAV_DATA_STREAM_ALL] = tuple(m for group in DATA_STREAMS.values() for m in group)

#: Fastest rate a stream may be set to, Hz (faster requests are clamped to it).
MAX_RATE_HZ = 100.0


class Streams:
    """Per-vehicle message intervals and due times.

    Args:
        n_vehicles: N.
    """

    def __init__(self, n_vehicles: int) -> None:
        rates = np.array([DEFAULT_RATES_HZ[m] for m in STREAMED])
        with np.errstate(divide="ignore"):
            default = np.where(rates > 0, 1.0 / np.where(rates > 0, rates, 1.0), np.inf)
        self.default_interval_s = default
        self.interval_s = np.tile(default, (n_vehicles, 1))
        self.next_s = np.zeros((n_vehicles, len(STREAMED)))

    def set_interval(self, vehicle: int, msg_id: int, interval_us: float, now_s: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: -1 disables, 0 restores the default, > 0 sets it.

        Returns:
            False for a message that is not streamed.
        """
        col = COLUMN.get(int(msg_id))
        if col is None or not math.isfinite(interval_us):
            return False
        if interval_us < 0:
            value = math.inf
        elif interval_us == 0:
            value = float(self.default_interval_s[col])
        else:
            value = max(interval_us / 1e6, 1.0 / MAX_RATE_HZ)
        self.interval_s[vehicle, col] = value
        self.next_s[vehicle, col] = now_s
        return True

    def interval_us(self, vehicle: int, msg_id: int) -> int:
        col = COLUMN.get(int(msg_id))
        if col is None:
            return 0
        value = self.interval_s[vehicle, col]
        return -1 if math.isinf(value) else round(value * 1e6)

    def set_stream(self, vehicle: int, stream_id: int, rate_hz: float, start: bool, now_s: float) -> None:
        """REQUEST_DATA_STREAM: a group of messages at one rate, or off."""
        for msg_id in DATA_STREAMS.get(int(stream_id), ()):
            interval = -1 if (not start or rate_hz <= 0) else 1e6 / min(rate_hz, MAX_RATE_HZ)
            self.set_interval(vehicle, msg_id, interval, now_s)

    def due(self, now_s: float, vehicles: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """Messages due at ``now_s`` among ``vehicles`` (indices), advancing their due times.

        Returns:
            ``(msg_id, vehicle indices)`` pairs.
        """
        if len(vehicles) == 0:
            return []
        nxt = self.next_s[vehicles]
        due = nxt <= now_s + 1e-9
        out = []
        if not due.any():
            return out
        interval = self.interval_s[vehicles]
        # keep the phase; after a stall, start again one interval from now (no burst)
        advanced = nxt + interval
        advanced = np.where(advanced <= now_s, now_s + interval, advanced)
        self.next_s[vehicles] = np.where(due, advanced, nxt)
        for col in np.flatnonzero(due.any(axis=0)):
            out.append((STREAMED[col], vehicles[due[:, col]]))
        return out
