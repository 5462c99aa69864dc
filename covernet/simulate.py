"""The whole-fleet dry run: every agent on the exact discretization of the 4th-order closed loop,
every follower deciding at the control rate from its in-neighbours' actual positions.

Between decisions each vehicle's autopilot shapes the setpoint it was sent as ArduCopter does
(:mod:`covernet.shaping`: WPNAV_SPEED, WPNAV_ACCEL) at the physics rate, and the loop tracks the
shaped setpoint with its velocity fed forward, as the sitl's vehicles do; without shaping the
loop tracks the setpoint itself, held over the control period (the paper's model as written).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from covernet.fleetseparation import separate_fleet
from covernet.gains import Gains, discretize
from covernet.law import FleetLaw
from covernet.network import Network
from covernet.regeneration import Regenerator
from covernet.separation import SeparationParams, clearance_of
from covernet.shaping import VEHICLE, ShapeLimits, shape
from covernet.targets import Targets
from covernet.zones import TargetIndex, planar

#: The shaping and the loop are stepped at this rate (the sitl's default physics rate).
PHYSICS_RATE_HZ = 100.0


@dataclass(frozen=True)
class Flight:
    """A dry run's record, sampled at every control tick.

    Attributes:
        t_s: ``(T,)`` seconds from the start.
        positions: ``(T, N, 3)`` actual positions, map frame, metres.
        setpoints: ``(T, N, 3)`` the setpoint each agent tracked from that tick.
        weights: ``(T, N_F, n+1)``.
        zone_counts: ``(T, N_F)`` targets seen in each follower's zone.
        zone_state: ``(T, N_F)`` :mod:`covernet.law` state codes.
        wall_s: seconds of computer time the run took.
    """

    t_s: np.ndarray
    positions: np.ndarray
    setpoints: np.ndarray
    weights: np.ndarray
    zone_counts: np.ndarray
    zone_state: np.ndarray
    wall_s: float


def simulate(
    network: Network,
    targets: Targets,
    gains: Gains,
    start_positions: np.ndarray,
    duration_s: float = 20.0,
    rate_hz: float = 20.0,
    epsilon: float = 1e-3,
    sigma_m: float = 2.0,
    resolution: int = 6,
    progress: Callable[[float], None] | None = None,
    follower_gains: Gains | None = None,
    separation: SeparationParams | None = None,
    normalization: str = "weighted",
    shaping: ShapeLimits | None = VEHICLE,
    physics_rate_hz: float = PHYSICS_RATE_HZ,
    on_tick: Callable[[int, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]
    | None = None,
) -> Flight:
    """Fly the fleet in process, with no network.

    Args:
        network: the coverage network; its leaders fly to their fixed targets.
        targets: the world's targets (the followers see only those in their zones).
        gains: the tracking law's gains.
        start_positions: ``(N, 3)`` where every agent starts, at rest.
        duration_s: flight time, seconds.
        rate_hz: control rate (decisions and setpoints), Hz.
        epsilon, sigma_m, resolution: of the weight QP and the regeneration.
        progress: called with the fraction done, about every 2 % of the run.
        follower_gains: the followers' gains when they differ from the leaders' (the paper's
            gains are per agent, ``K_j = diag(k_j,i)``).
        separation: keep vehicles apart (:mod:`covernet.separation`, each agent seeing the
            vehicles within its sensor's range) and place each follower clear of the agents
            ranked before it (:mod:`covernet.placement`, as the plan does); None flies the
            paper's law as written.
        normalization: the centroid's form, as the plan's.
        shaping: the autopilot's target shaping; None hands each setpoint to the loop as it is
            (held over the control period, the exact discretization at the control rate).
        physics_rate_hz: the rate the shaping and the loop are stepped at (a multiple of
            ``rate_hz``); only with shaping.
        on_tick: called at every control tick ``k`` as it is computed, with ``(k, t_s,
            positions (N, 3), setpoints (N, 3), weights (N_F, n+1), zone counts (N_F,),
            zone states (N_F,))``: the rows the :class:`Flight` will hold (a live view streams
            them). It must not keep the arrays past the call.

    Returns:
        The :class:`Flight`, ``T = duration * rate + 1`` samples.
    """
    started = time.perf_counter()
    dim = network.dim
    pts = planar(targets.positions, dim)
    index = TargetIndex(pts, targets.intensity)
    law = FleetLaw(
        network,
        index,
        Regenerator(pts, targets.intensity, sigma_m, resolution),
        epsilon,
        normalization,
        None if separation is None else clearance_of(separation),
    )
    dt = 1.0 / rate_hz
    steps = round(duration_s * rate_hz)
    sub = 1 if shaping is None else max(1, round(physics_rate_hz / rate_hz))
    if shaping is not None and abs(sub * rate_hz - physics_rate_hz) > 1e-6 * physics_rate_hz:
        raise ValueError(f"physics_rate_hz {physics_rate_hz} must be a multiple of rate_hz {rate_hz}")
    step_s = dt / sub
    f_gains = follower_gains or gains
    ad, bd = discretize(gains, step_s)
    ad_f, bd_f = discretize(f_gains, step_s)
    n_lead = network.n_boundary + 1
    n = network.n_agents
    # the feed-forward enters as k3 v_d + k4 r_d = k4 (r_d + (k3/k4) v_d)
    lead_s = np.where(np.arange(n) < n_lead, gains.k3 / gains.k4, f_gains.k3 / f_gains.k4)[:, None]
    state = np.zeros((4, n, 3))
    state[0] = start_positions
    shaped = np.array(start_positions, dtype=float)
    shaped_vel = np.zeros((n, 3))
    no_feed = np.zeros((n, 3))
    n_f = len(network.in_neighbours)
    rec_pos = np.empty((steps + 1, n, 3))
    rec_set = np.empty((steps + 1, n, 3))
    rec_w = np.empty((steps + 1, n_f, dim + 1))
    rec_cnt = np.empty((steps + 1, n_f), dtype=np.int32)
    rec_state = np.empty((steps + 1, n_f), dtype=np.int8)
    every = max(1, steps // 50)
    for k in range(steps + 1):
        setpoints, w, count, zstate = law.decide(state[0], network.leader_positions, state[1])
        if separation is not None:
            setpoints = separate_fleet(setpoints, state[0], state[1], separation)
        rec_pos[k] = state[0]
        rec_set[k] = setpoints
        rec_w[k] = w
        rec_cnt[k] = count
        rec_state[k] = zstate
        if on_tick is not None:
            on_tick(k, k * dt, rec_pos[k], rec_set[k], rec_w[k], rec_cnt[k], rec_state[k])
        for _ in range(sub):
            if shaping is None:
                target = setpoints
            else:
                shaped, shaped_vel, _ = shape(
                    shaped,
                    shaped_vel,
                    setpoints,
                    no_feed,
                    step_s,
                    shaping.speed_xy_m_s,
                    shaping.speed_up_m_s,
                    shaping.speed_dn_m_s,
                    shaping.accel_m_s2,
                )
                target = shaped + lead_s * shaped_vel
            lead, foll = state[:, :n_lead], state[:, n_lead:]
            state = np.concatenate(
                [
                    np.einsum("ij,jnc->inc", ad, lead) + bd[:, None, None] * target[None, :n_lead],
                    np.einsum("ij,jnc->inc", ad_f, foll) + bd_f[:, None, None] * target[None, n_lead:],
                ],
                axis=1,
            )
        if progress is not None and k % every == 0:
            progress(k / steps if steps else 1.0)
    t = np.arange(steps + 1) * dt
    return Flight(t, rec_pos, rec_set, rec_w, rec_cnt, rec_state, time.perf_counter() - started)
