"""The fleet's battery packs (:class:`Battery`): current from thrust, consumed charge, voltage
and remaining percent, one entry per vehicle.
"""

from __future__ import annotations

import numpy as np

from sitl.airframe import Airframe
from sitl.fleetargs import as_rows, check_dt


class Battery:
    """Every vehicle's pack: current from thrust, consumed charge, voltage, remaining charge.

    Current is ``idle + hover * (thrust / weight)^1.5``, the second part only while armed;
    the open-circuit voltage falls linearly from 4.2 V a cell when full to 3.3 V when empty,
    and sags by ``current * resistance``.

    Attributes (all ``(N,)``):
        current_a: pack current over the last step, amperes.
        voltage_v: terminal voltage, volts.
        consumed_mah: charge drawn since full, mAh.
        remaining_pct: charge left, percent of capacity (0..100).
    """

    FULL_CELL_V = 4.2
    EMPTY_CELL_V = 3.3

    def __init__(self, n_vehicles: int, airframe: Airframe) -> None:
        self.n = int(n_vehicles)
        self.airframe = airframe
        self.current_a = np.zeros(self.n)
        self.consumed_mah = np.zeros(self.n)
        self.remaining_pct = np.full(self.n, 100.0)
        self.voltage_v = self._open_circuit_v(self.remaining_pct)

    def _open_circuit_v(self, remaining_pct: np.ndarray) -> np.ndarray:
        span = self.FULL_CELL_V - self.EMPTY_CELL_V
        return self.airframe.battery_cells * (self.EMPTY_CELL_V + span * np.asarray(remaining_pct) / 100.0)

    def reset(self, index) -> None:
        """Fit full packs to the indexed vehicles (index, index array, slice or bool mask)."""
        self.current_a[index] = 0.0
        self.consumed_mah[index] = 0.0
        self.remaining_pct[index] = 100.0
        self.voltage_v[index] = self._open_circuit_v(100.0)

    def step(self, dt_s: float, thrust_n: np.ndarray, armed: np.ndarray) -> None:
        """Draw ``dt_s`` seconds of current.

        Args:
            dt_s: seconds.
            thrust_n: ``(N,)`` thrust, newtons.
            armed: ``(N,)`` bool, motors running.
        """
        dt_s = check_dt(dt_s)
        af = self.airframe
        load = np.maximum(as_rows(thrust_n, self.n, None, "thrust_n"), 0.0) / af.weight_n
        armed = np.broadcast_to(np.asarray(armed, dtype=bool), (self.n,))
        self.current_a = af.idle_current_a + np.where(armed, af.hover_current_a * load**1.5, 0.0)
        self.consumed_mah = self.consumed_mah + self.current_a * dt_s / 3.6  # A s -> mAh
        self.remaining_pct = np.clip(100.0 * (1.0 - self.consumed_mah / af.battery_capacity_mah), 0.0, 100.0)
        self.voltage_v = self._open_circuit_v(self.remaining_pct) - self.current_a * af.battery_resistance_ohm
