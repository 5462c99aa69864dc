"""The airframe: the physical and autopilot constants every vehicle of a fleet shares, and gravity.

Units are SI (kg, N, rad, s, A, V, ohm) except the pack's capacity (mAh); the derived thrust
limits are in newtons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Standard gravity, m/s^2.
GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class Airframe:
    """Physical and autopilot constants shared by every vehicle of a fleet.

    Attributes:
        mass_kg: take-off mass.
        max_thrust_to_weight: full thrust over weight (> 1).
        min_thrust_fraction: idle thrust of an armed vehicle, as a fraction of its weight.
        max_tilt_rad: largest angle between the thrust axis and the vertical (< pi/2).
        max_thrust_rate_n_s: slew limit on the thrust rate ``p'``.
        max_angular_rate_rad_s: limit on each Euler angle rate.
        drag_per_s: linear drag on velocity while disarmed (under the law the linearization
            would cancel it, so it is not modelled then).
        ground_friction: largest ratio of horizontal to downward specific force the ground holds.
        k5, k6: yaw law ``psi'' = -k5 psi' - k6 (psi - psi_d)``, 1/s and 1/s^2.
        battery_capacity_mah, battery_cells: the pack.
        hover_current_a: pack current at hover thrust; it scales as ``(thrust/weight)^1.5``.
        idle_current_a: current drawn whether or not the motors run (avionics).
        battery_resistance_ohm: pack internal resistance, for the voltage sag.
    """

    mass_kg: float = 1.5
    max_thrust_to_weight: float = 2.5
    min_thrust_fraction: float = 0.1
    max_tilt_rad: float = math.radians(45.0)
    max_thrust_rate_n_s: float = 200.0
    max_angular_rate_rad_s: float = math.radians(360.0)
    drag_per_s: float = 0.1
    ground_friction: float = 0.5
    k5: float = 4.0
    k6: float = 4.0
    battery_capacity_mah: float = 5000.0
    battery_cells: int = 4
    hover_current_a: float = 15.0
    idle_current_a: float = 0.5
    battery_resistance_ohm: float = 0.02

    def __post_init__(self) -> None:
        checks = {
            "mass_kg must be > 0": self.mass_kg > 0,
            "max_thrust_to_weight must be > 1": self.max_thrust_to_weight > 1,
            "min_thrust_fraction must be in (0, 1)": 0 < self.min_thrust_fraction < 1,
            "max_tilt_rad must be in (0, pi/2)": 0 < self.max_tilt_rad < math.pi / 2,
            "max_thrust_rate_n_s must be > 0": self.max_thrust_rate_n_s > 0,
            "max_angular_rate_rad_s must be > 0": self.max_angular_rate_rad_s > 0,
            "drag_per_s must be >= 0": self.drag_per_s >= 0,
            "ground_friction must be >= 0": self.ground_friction >= 0,
            "k5 and k6 must be > 0": self.k5 > 0 and self.k6 > 0,
            "battery_capacity_mah must be > 0": self.battery_capacity_mah > 0,
            "battery_cells must be >= 1": self.battery_cells >= 1,
            "currents must be >= 0": self.hover_current_a >= 0 and self.idle_current_a >= 0,
            "battery_resistance_ohm must be >= 0": self.battery_resistance_ohm >= 0,
        }
        failed = [message for message, ok in checks.items() if not ok]
        if failed:
            raise ValueError(f"invalid airframe: {'; '.join(failed)}")

    @property
    def weight_n(self) -> float:
        return self.mass_kg * GRAVITY_M_S2

    @property
    def min_thrust_n(self) -> float:
        return self.min_thrust_fraction * self.weight_n

    @property
    def max_thrust_n(self) -> float:
        return self.max_thrust_to_weight * self.weight_n
