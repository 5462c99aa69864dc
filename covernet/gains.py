"""Tracking gains of the feedback-linearized quadcopter and its exact discretization.

With exact feedback linearization every agent is ``r'''' = v`` per axis, and the paper's law
``v = -k1 r''' - k2 r'' - k3 r' + k4 (r_d - r)`` gives the characteristic polynomial
``s^4 + k1 s^3 + k2 s^2 + k3 s + k4``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covernet.errors import GainError


@dataclass(frozen=True)
class Gains:
    """``k1..k4`` of the law, Hurwitz-checked on construction."""

    k1: float
    k2: float
    k3: float
    k4: float

    def __post_init__(self) -> None:
        check_hurwitz(self.as_array())

    def as_array(self) -> np.ndarray:
        return np.array([self.k1, self.k2, self.k3, self.k4], dtype=float)

    def poles(self) -> np.ndarray:
        """The four closed-loop poles, rad/s."""
        return np.roots(np.concatenate([[1.0], self.as_array()]))


def check_hurwitz(k: np.ndarray) -> None:
    """Reject gains whose polynomial has a root with a non-negative real part.

    Uses the Routh-Hurwitz conditions for a quartic: all ``k > 0``, ``k1 k2 > k3`` and
    ``k1 k2 k3 > k3^2 + k1^2 k4``.

    Raises:
        GainError: naming the failed condition.
    """
    k = np.asarray(k, dtype=float)
    if k.shape != (4,) or not np.isfinite(k).all():
        raise GainError("gains must be four finite numbers [k1, k2, k3, k4]")
    k1, k2, k3, k4 = k
    if (k <= 0).any():
        raise GainError(f"gains {k.tolist()} are not Hurwitz: every k must be > 0")
    with np.errstate(over="ignore"):
        second, third, bound = k1 * k2, k1 * k2 * k3, k3**2 + k1**2 * k4
    if not np.isfinite([second, third, bound]).all():
        raise GainError(f"gains {k.tolist()} are too large to check: the Hurwitz test overflows")
    if second <= k3:
        raise GainError(f"gains {k.tolist()} are not Hurwitz: k1*k2 must exceed k3")
    if third <= bound:
        raise GainError(f"gains {k.tolist()} are not Hurwitz: k1*k2*k3 must exceed k3^2 + k1^2*k4")


def gains_from_poles(poles: list[complex] | np.ndarray) -> Gains:
    """Pole placement: the gains whose closed loop has these four poles.

    Args:
        poles: four poles in rad/s; complex ones must come with their conjugates.

    Raises:
        GainError: not four poles, an unpaired complex pole, or a pole not in the open left
            half plane.
    """
    p = np.asarray(poles, dtype=complex)
    if p.shape != (4,) or not np.isfinite(p).all():
        raise GainError("pole placement needs exactly four finite poles")
    if (p.real >= 0).any():
        raise GainError(f"poles {p.tolist()} must all have negative real parts")
    coeffs = np.poly(p)
    if np.abs(coeffs.imag).max() > 1e-9 * np.abs(coeffs).max():
        raise GainError("complex poles must come in conjugate pairs")
    k = coeffs.real[1:]
    return Gains(*(float(v) for v in k))


def closed_loop_matrices(gains: Gains) -> tuple[np.ndarray, np.ndarray]:
    """Continuous closed loop of one axis, state ``[r, r', r'', r''']``: ``x' = A x + B r_d``."""
    k1, k2, k3, k4 = gains.as_array()
    a = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [-k4, -k3, -k2, -k1]])
    b = np.array([0.0, 0.0, 0.0, k4])
    return a, b


def discretize(gains: Gains, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization of the closed loop over one step.

    Args:
        gains: the law's gains.
        dt_s: step, seconds (> 0).

    Returns:
        ``Ad`` ``(4, 4)`` and ``Bd`` ``(4,)`` with ``x[k+1] = Ad x[k] + Bd r_d[k]``, where
        ``r_d`` is held over the step.
    """
    if not dt_s > 0:
        raise ValueError("dt_s must be positive")
    a, b = closed_loop_matrices(gains)
    aug = np.zeros((5, 5))
    aug[:4, :4] = a
    aug[:4, 4] = b
    import scipy.linalg  # the sitl's and the dry run's only: a bridge flies without scipy

    phi = scipy.linalg.expm(aug * dt_s)
    return phi[:4, :4], phi[:4, 4]
