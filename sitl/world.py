"""The world: the targets no agent is given, the simulated onboard sensor that sees those
inside a zone (the ``world/targets`` queryable), and every vehicle's proximity sensor
(``world/nearby/<id>``)."""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh
from scipy.spatial import cKDTree

from covernet import geometry
from covernet.regeneration import Regenerator
from covernet.separation import BAND_M, SeparationParams, report_radius_m, reported_pairs
from covernet.targets import Targets
from covernet.zones import TargetIndex, planar
from fleet import keys
from fleet.codecs import MAX_QUERY_BYTES, CodecError, Nearby, ZoneQuery, ZoneTargets

log = logging.getLogger(__name__)


class TargetSensor:
    """The targets and the zone sensor.

    Args:
        targets: the world's targets.
        dim: the mission's dimension (2: the zone test uses the horizontal plane).
        sigma_m, resolution: of the regeneration answered for an empty zone.
        epsilon: the mission's weight bound: a zone whose targets all lie within it of a face
            (:func:`covernet.geometry.counted`) counts none, and is regenerated.
    """

    def __init__(
        self, targets: Targets, dim: int, sigma_m: float = 2.0, resolution: int = 6, epsilon: float = 1e-3
    ) -> None:
        self.targets = targets
        self.dim = dim
        self.epsilon = epsilon
        pts = planar(targets.positions, dim)
        self.index = TargetIndex(pts, targets.intensity)
        self.regenerator = Regenerator(pts, targets.intensity, sigma_m, resolution)

    def sense(self, query: ZoneQuery) -> ZoneTargets:
        """The targets in a zone (widened by its margin); for a zone that holds none (or, asked
        for the zone itself, counts none: only targets on its boundary), or when the query asks
        for them, the regenerated targets of the zone itself, flagged as such.

        Raises:
            CodecError: a zone of the wrong dimension.
        """
        zone = np.asarray(query.zone, dtype=float)
        if zone.shape != (self.dim + 1, self.dim):
            raise CodecError(
                f"zone: this world's zones have {self.dim + 1} vertices of {self.dim} coordinates"
            )
        if query.regenerate:
            return self._regenerated(zone)
        wide = query.widened()
        hits = self.index.query(wide[None])
        # asked for the zone itself (its follower found none inside): targets only on its
        # boundary count for no zone, so the answer is the regeneration, as in the plan
        counts = len(hits.index) > 0 and (
            query.margin_m > 0 or geometry.counted(hits.coords, self.epsilon).any()
        )
        if counts:
            idx = np.sort(hits.index)
            return ZoneTargets(self.targets.positions[idx], self.targets.intensity[idx], False)
        return self._regenerated(zone)

    def _regenerated(self, zone: np.ndarray) -> ZoneTargets:
        """The zone's regenerated targets (none for a flat zone)."""
        if geometry.degenerate(zone[None])[0]:
            return ZoneTargets(np.zeros((0, 3)), np.zeros(0), False)
        pts, inten = self.regenerator.samples(zone)
        pos = np.zeros((len(pts), 3))
        pos[:, : self.dim] = pts
        return ZoneTargets(pos, inten, True)


@dataclass
class SensorStats:
    """What the sensor answered."""

    queries: int = 0
    answered: int = 0
    rejected: int = 0
    regenerated: int = 0
    latency_s: list[float] = field(default_factory=list)


class SensorService:
    """The ``world/targets`` queryable on a Zenoh session.

    A query is answered inside zenoh's callback, as zenoh's own queryable examples do: the
    answer costs about 0.1 ms for a 500-target world, and handing it to another Python thread
    would cost more than that in wake-up and GIL latency. It does not hold up the physics: a
    query over ``MAX_QUERY_BYTES`` is refused before it is copied, and the zone test and the
    answer are numpy operations that release the GIL (``tests/test_sitl.py`` floods it).

    Args:
        session: an open Zenoh session.
        fleet_name: the fleet's name (the key prefix).
        world: the world to sense.
    """

    def __init__(self, session, fleet_name: str, world: TargetSensor) -> None:
        self.world = world
        self.stats = SensorStats()
        self._lock = threading.Lock()
        self.key = keys.world_targets(fleet_name)
        self._queryable = session.declare_queryable(self.key, self._on_query)

    def _on_query(self, query) -> None:
        started = time.perf_counter()
        stats = self.stats
        try:
            raw = query.payload
            if raw is not None and len(raw) > MAX_QUERY_BYTES:  # refused before a copy or a parse
                raise CodecError(f"zone query of {len(raw)} bytes (at most {MAX_QUERY_BYTES})")
            payload = raw.to_bytes() if raw is not None else b""
            answer = self.world.sense(ZoneQuery.decode(payload))
            query.reply(self.key, answer.encode())
            with self._lock:
                stats.queries += 1
                stats.answered += 1
                stats.regenerated += int(answer.regenerated)
                if len(stats.latency_s) >= 100_000:
                    del stats.latency_s[:50_000]
                stats.latency_s.append(time.perf_counter() - started)
        except CodecError as exc:
            with self._lock:
                stats.queries += 1
                stats.rejected += 1
            try:
                query.reply_err(f"bad zone query: {exc}".encode())
            except Exception:
                pass
        except Exception:
            with self._lock:
                stats.queries += 1
                stats.rejected += 1
            log.exception("world sensor failed on a query")

    def close(self) -> None:
        try:
            self._queryable.undeclare()
        except Exception:
            pass


def level_pairs(
    pos_m: np.ndarray, airborne: np.ndarray, radius_m: float, band_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle index pairs ``(a, b)`` (each ``(P,)``), both airborne, within ``radius_m`` of
    each other horizontally and ``band_m`` vertically.

    Args:
        pos_m: ``(N, 3)`` map frame; airborne: ``(N,)`` bool.
    """
    idx = np.flatnonzero(airborne)
    empty = np.zeros(0, dtype=np.int64)
    if len(idx) < 2:
        return empty, empty
    pairs = cKDTree(pos_m[idx, :2]).query_pairs(radius_m, output_type="ndarray")
    if len(pairs) == 0:
        return empty, empty
    a, b = idx[pairs[:, 0]], idx[pairs[:, 1]]
    same = np.abs(pos_m[a, 2] - pos_m[b, 2]) <= band_m
    return a[same], b[same]


class ProximityService:
    """Every vehicle's proximity sensor (an ADS-B In or Remote ID receiver): ``world/nearby/<id>``
    carries, with their ids, the vehicles within ``band_m`` vertically that can matter to agent
    ``id`` at the two vehicles' speeds (:func:`covernet.separation.report_radius_m`: at least
    ``NEAR_M``, at most the receiver's range ``sense_m``), published while it has any, and once
    empty when the last one leaves.

    Args:
        session: an open Zenoh session.
        fleet_name: the fleet's name (the key prefix).
        agent_ids: ``(N,)`` the agent each vehicle index flies.
        params: the mission's separation (its ranges, latency and braking).
        band_m: vertical band (vehicles above or below it do not share the altitude).
    """

    def __init__(
        self,
        session,
        fleet_name: str,
        agent_ids: list[int],
        params: SeparationParams,
        band_m: float = BAND_M,
    ) -> None:
        self.session = session
        self.fleet_name = fleet_name
        self.agent_ids = agent_ids
        self._ids = np.asarray(agent_ids, dtype=np.int64)
        self.params = params
        self.band_m = band_m
        self.reports = 0
        self._publishers: dict[int, object] = {}
        self._near_last: set[int] = set()

    def publish(self, sim_time_s: float, pos_m: np.ndarray, vel_m_s: np.ndarray, airborne: np.ndarray) -> int:
        """One reading for every airborne vehicle with someone near. Returns reports sent.

        Args:
            pos_m, vel_m_s: ``(N, 3)`` map frame; airborne: ``(N,)`` bool.
        """
        speed = np.hypot(vel_m_s[:, 0], vel_m_s[:, 1])
        fastest = float(speed[airborne].max(initial=0.0))
        radius = float(report_radius_m(self.params, fastest, fastest))
        a, b = level_pairs(pos_m, airborne, radius, self.band_m)
        a, b = reported_pairs(pos_m, vel_m_s, self.params, np.column_stack([a, b]))
        near: dict[int, list[int]] = {}
        for i, j in zip(a.tolist(), b.tolist(), strict=True):
            near.setdefault(i, []).append(j)
            near.setdefault(j, []).append(i)
        none = np.zeros((0, 3))
        for i, js in near.items():
            reading = Nearby(self.agent_ids[i], sim_time_s, pos_m[js], vel_m_s[js], self._ids[js])
            self._put(self.agent_ids[i], reading)
        # one empty reading when the last vehicle leaves, so that a bridge can tell "nobody
        # near" from a reading that is late
        for i in self._near_last - near.keys():
            empty = Nearby(self.agent_ids[i], sim_time_s, none, none, np.zeros(0, dtype=np.int64))
            self._put(self.agent_ids[i], empty, must_arrive=True)
        self._near_last = set(near)
        self.reports += len(near)
        return len(near)

    def _put(self, agent: int, reading: Nearby, must_arrive: bool = False) -> None:
        if must_arrive:
            # a reading is replaced 50 ms later, so dropping one under congestion is fine; the
            # empty one is sent once, and a CPU-starved sender dropped it (the bridge then
            # waited NEARBY_HOLD_S before it flew free)
            self.session.put(
                keys.world_nearby(self.fleet_name, agent),
                reading.encode(),
                congestion_control=zenoh.CongestionControl.BLOCK,
                express=True,
            )
            return
        pub = self._publishers.get(agent)
        if pub is None:
            pub = self._publishers[agent] = self.session.declare_publisher(
                keys.world_nearby(self.fleet_name, agent), express=True
            )
        pub.put(reading.encode())

    def close(self) -> None:
        for pub in self._publishers.values():
            try:
                pub.undeclare()
            except Exception:
                pass


class SeparationWatch:
    """The true closest approach of the flight: the smallest horizontal distance between two
    airborne vehicles within ``band_m`` of each other's altitude, checked at every physics step
    (ground truth; a ground station sees positions of different ages).

    Args:
        agent_ids: ``(N,)`` the agent each vehicle index flies.
        watch_m: pairs farther apart than this are not looked at.
    """

    def __init__(self, agent_ids: list[int], watch_m: float = 3.0, band_m: float = 2.0) -> None:
        self.agent_ids = agent_ids
        self.watch_m = watch_m
        self.band_m = band_m
        self.distance_m = math.inf
        self.t_s: float | None = None
        self.agents: tuple[int, int] | None = None

    def update(self, sim_time_s: float, pos_m: np.ndarray, airborne: np.ndarray) -> None:
        """Args: pos_m ``(N, 3)`` map frame; airborne ``(N,)`` bool."""
        a, b = level_pairs(pos_m, airborne, min(self.watch_m, self.distance_m), self.band_m)
        if len(a) == 0:
            return
        d = np.hypot(*(pos_m[a, :2] - pos_m[b, :2]).T)
        k = int(np.argmin(d))
        if d[k] < self.distance_m:
            self.distance_m = float(d[k])
            self.t_s = sim_time_s
            self.agents = (self.agent_ids[int(a[k])], self.agent_ids[int(b[k])])

    def report(self) -> dict:
        return {
            "min_separation_m": None if math.isinf(self.distance_m) else round(self.distance_m, 4),
            "min_separation_t_s": None if self.t_s is None else round(self.t_s, 3),
            "min_separation_agents": None if self.agents is None else list(self.agents),
        }
