"""The world: the targets no agent is given, and the simulated onboard sensor that sees those
inside a zone (the ``world/targets`` queryable)."""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from covernet import geometry
from covernet.regeneration import Regenerator
from covernet.targets import Targets
from covernet.zones import TargetIndex, planar
from fleet import keys
from fleet.codecs import CodecError, ZoneQuery, ZoneTargets

log = logging.getLogger(__name__)


class World:
    """The targets and the zone sensor.

    Args:
        targets: the world's targets.
        dim: the mission's dimension (2: the zone test uses the horizontal plane).
        sigma_m, resolution: of the regeneration answered for an empty zone.
    """

    def __init__(self, targets: Targets, dim: int, sigma_m: float = 2.0, resolution: int = 6) -> None:
        self.targets = targets
        self.dim = dim
        pts = planar(targets.positions, dim)
        self.index = TargetIndex(pts, targets.intensity)
        self.regenerator = Regenerator(pts, targets.intensity, sigma_m, resolution)

    def sense(self, query: ZoneQuery) -> ZoneTargets:
        """The targets in a zone (widened by its margin); for a zone that holds none, the
        regenerated targets of the zone itself, flagged as such.

        Raises:
            CodecError: a zone of the wrong dimension.
        """
        zone = np.asarray(query.zone, dtype=float)
        if zone.shape != (self.dim + 1, self.dim):
            raise CodecError(
                f"zone: this world's zones have {self.dim + 1} vertices of {self.dim} coordinates"
            )
        wide = query.widened()
        hits = self.index.query(wide[None])
        if len(hits.index):
            idx = np.sort(hits.index)
            return ZoneTargets(self.targets.positions[idx], self.targets.intensity[idx], False)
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

    Queries are handed from zenoh's callback thread to a worker thread, which computes and
    replies (zenoh's callbacks must not block or call back into zenoh).

    Args:
        session: an open Zenoh session.
        fleet_name: the fleet's name (the key prefix).
        world: the world to sense.
    """

    def __init__(self, session, fleet_name: str, world: World) -> None:
        self.world = world
        self.stats = SensorStats()
        self._queue: queue.Queue = queue.Queue(maxsize=4096)
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._serve, name="world-sensor", daemon=True)
        self._worker.start()
        self.key = keys.world_targets(fleet_name)
        self._queryable = session.declare_queryable(self.key, self._on_query)

    def _on_query(self, query) -> None:
        try:
            self._queue.put_nowait((time.perf_counter(), query))
        except queue.Full:
            self.stats.rejected += 1  # dropped: the querier times out, as for a lost packet

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                started, query = self._queue.get(timeout=0.2)
            except queue.Empty:
                continue
            self.stats.queries += 1
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                answer = self.world.sense(ZoneQuery.decode(payload))
                query.reply(self.key, answer.encode())
                self.stats.answered += 1
                self.stats.regenerated += int(answer.regenerated)
                if len(self.stats.latency_s) < 100_000:
                    self.stats.latency_s.append(time.perf_counter() - started)
            except CodecError as exc:
                self.stats.rejected += 1
                try:
                    query.reply_err(f"bad zone query: {exc}".encode())
                except Exception:
                    pass
            except Exception:
                self.stats.rejected += 1
                log.exception("world sensor failed on a query")
            finally:
                query.drop()

    def close(self) -> None:
        self._stop.set()
        self._worker.join(timeout=2.0)
        try:
            self._queryable.undeclare()
        except Exception:
            pass
