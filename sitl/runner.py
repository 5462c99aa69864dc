"""The sitl process: steps the fleet at a fixed rate, paced to the wall clock times a speed
factor, serving MAVLink between steps and the world sensor on Zenoh."""

from __future__ import annotations

import logging
import math
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from fleet import keys
from fleet.fleetfile import Fleet
from fleet.processreports import SitlReport
from fleet.zsession import ZenohUnavailableError, open_client
from sitl.server import VehicleServer
from sitl.simulator import FleetSim
from sitl.world import ProximityService, SensorService, SeparationWatch, TargetSensor

log = logging.getLogger(__name__)

#: Seconds between status lines in the log.
STATUS_PERIOD_S = 10.0
#: Proximity readings per simulated second, and the height above which a vehicle senses.
NEARBY_RATE_HZ = 20.0
AIRBORNE_M = 0.5


@dataclass(frozen=True)
class SitlOptions:
    """How to run: physics model and rate, speed factor, and whether to serve the world."""

    physics: str = "quad14"
    rate_hz: float = 100.0
    speedup: float = 1.0
    world: bool = True
    targets_override: str | None = None
    zenoh_timeout_s: float = 30.0
    zenoh_config: Path | None = None


class Sitl:
    """The whole simulator, ready to :meth:`run`.

    Args:
        fleet: the fleet file.
        options: how to run.
        signing_keys: per-vehicle MAVLink 2 signing keys, if the fleet signs its links.
    """

    def __init__(self, fleet: Fleet, options: SitlOptions, signing_keys: list[bytes] | None = None) -> None:
        self.fleet = fleet
        self.options = options
        self.stop_event = threading.Event()
        self.sim = FleetSim(fleet, options.physics, options.rate_hz, options.speedup)
        self.server = VehicleServer(self.sim, signing_keys)
        self.session = None
        self.sensor: SensorService | None = None
        self.proximity: ProximityService | None = None
        self.watch = SeparationWatch([v.agent_id for v in fleet.vehicles])
        self.token = None
        self._world_lock = threading.Lock()  # the world attaches from its own thread
        self._world_thread: threading.Thread | None = None
        self._closed = False
        self.overruns = 0
        self.steps = 0
        self.started_wall: float | None = None

    def start_world(self, wait: bool = False) -> None:
        """Connect to the fleet's router and serve the ``world/targets`` queryable and the
        proximity readings: at once with ``wait`` (raising :class:`ZenohUnavailableError`), else
        from a thread that keeps trying while the vehicles are served (as ArduPilot's SITL flies
        without a companion computer, the vehicles need no router)."""
        if wait:
            self._attach_world()
            return
        self._world_thread = threading.Thread(
            target=self._attach_world_until_stopped, name="world", daemon=True
        )
        self._world_thread.start()

    def _attach_world_until_stopped(self) -> None:
        while not self.stop_event.is_set():
            try:
                self._attach_world()
                return
            except ZenohUnavailableError as exc:
                log.warning("world sensor not attached: %s; the vehicles are served meanwhile", exc)
            except Exception:
                log.exception("world sensor not attached; the vehicles are served without it")
                return

    def _attach_world(self) -> None:
        f = self.fleet
        targets = f.targets(self.options.targets_override)
        world = TargetSensor(
            targets,
            f.mission.dim,
            f.mission.regeneration_sigma_m,
            f.mission.regeneration_resolution,
            f.mission.epsilon,
        )
        session = open_client(
            f.zenoh.router,
            self.options.zenoh_config or f.zenoh.config,
            self.options.zenoh_timeout_s,
            self.stop_event.is_set,
        )
        with self._world_lock:
            if self._closed:
                session.close()
                return
            self.session = session
            self.sensor = SensorService(session, f.name, world)
            sep = f.mission.separation
            if sep is not None:
                ids = [v.agent_id for v in f.vehicles]
                self.proximity = ProximityService(session, f.name, ids, sep)
            self.token = session.liveliness().declare_token(keys.alive(f.name, "sitl"))
        log.info("world sensor: %d targets (%s) behind %s", len(targets), targets.name, self.sensor.key)

    def run(self, duration_s: float | None = None) -> None:
        """Step until stopped (or for ``duration_s`` of simulated time)."""
        sim = self.sim
        dt_wall = sim.dt_s / self.options.speedup
        next_wall = time.monotonic()
        self.started_wall = next_wall
        self._sim_at_start = sim.time_s
        last_status = next_wall
        last_expiry = next_wall
        last_nearby_s = -math.inf
        v0, vn = self.fleet.vehicles[0], self.fleet.vehicles[-1]
        log.info(
            "sitl: %d vehicles (%s physics at %.0f Hz, %.3gx real time) on udp %s:%d..%d",
            sim.n,
            self.options.physics,
            self.options.rate_hz,
            self.options.speedup,
            v0.host,
            v0.port,
            vn.port,
        )
        while not self.stop_event.is_set():
            self.server.poll(0.0)
            # serve traffic until the step is due: poll returns as soon as a datagram arrives,
            # and stepping then would run the simulation ahead of the wall clock
            while (wait := next_wall - time.monotonic()) > 0 and not self.stop_event.is_set():
                self.server.poll(wait)
            sim.step()
            dyn = sim.dynamics
            self.watch.update(sim.time_s, dyn.pos_m, dyn.pos_m[:, 2] > AIRBORNE_M)
            self.server.telemetry()
            self.steps += 1
            next_wall += dt_wall
            now = time.monotonic()
            if now - next_wall > 0.25:
                # too far behind to catch up: drop the backlog rather than run in a burst
                self.overruns += 1
                next_wall = now
            if self.proximity is not None and sim.time_s - last_nearby_s >= 1.0 / NEARBY_RATE_HZ:
                last_nearby_s = sim.time_s
                dyn = sim.dynamics
                self.proximity.publish(sim.time_s, dyn.pos_m, dyn.vel_m_s, dyn.pos_m[:, 2] > AIRBORNE_M)
            if now - last_expiry > 1.0:
                self.server.expire_clients()
                last_expiry = now
            if now - last_status > STATUS_PERIOD_S:
                last_status = now
                self._status()
            if duration_s is not None and sim.time_s >= duration_s:
                break

    def _status(self) -> None:
        sim = self.sim
        armed = int(sim.autopilot.armed.sum())
        clients = sum(len(c) for c in self.server.clients)
        refused = sum(c.refused for c in self.server.counters)
        dropped = sum(link.stats.rejected for link in self.server.links)
        sensor = self.sensor.stats.answered if self.sensor else 0
        lat = sorted(self.sensor.stats.latency_s[-1000:]) if self.sensor else []
        p50 = lat[len(lat) // 2] * 1e3 if lat else float("nan")
        log.info(
            "t=%.1f s: %d armed, %d clients, %d refused, %d dropped, %d sensor answers (service p50 %.3f ms), %d overruns",
            sim.time_s,
            armed,
            clients,
            refused,
            dropped,
            sensor,
            p50,
            self.overruns,
        )

    def stats(self) -> SitlReport:
        """Counters of the run: simulated time, its pace, overruns, what was received and refused."""
        wall = time.monotonic() - self.started_wall if self.started_wall is not None else 0.0
        sim_s = self.sim.time_s - getattr(self, "_sim_at_start", 0.0)
        counters = self.server.counters
        closest = self.watch.report()
        return SitlReport(
            vehicles=self.sim.n,
            sim_time_s=round(self.sim.time_s, 3),
            wall_s=round(wall, 3),
            real_time_factor=round(sim_s / wall, 4) if wall > 0 else 0.0,
            speedup=self.options.speedup,
            overruns=self.overruns,
            min_separation_m=closest["min_separation_m"],
            min_separation_t_s=closest["min_separation_t_s"],
            min_separation_agents=closest["min_separation_agents"],
            messages=sum(c.messages for c in counters),
            setpoints=sum(c.setpoints for c in counters),
            commands=sum(c.commands for c in counters),
            refused=sum(c.refused for c in counters),
            foreign=sum(c.foreign for c in counters),
            impaired=sum(c.impaired for c in counters),
            dropped=sum(link.stats.rejected for link in self.server.links),
            sensor_answers=self.sensor.stats.answered if self.sensor else 0,
            sensor_rejected=self.sensor.stats.rejected if self.sensor else 0,
        )

    def close(self) -> None:
        self.stop_event.set()
        with self._world_lock:
            self._closed = True
        if self.sensor is not None:
            self.sensor.close()
        if self.proximity is not None:
            self.proximity.close()
        if self.token is not None:
            try:
                self.token.undeclare()
            except Exception:
                pass
        if self.session is not None:
            self.session.close()
        self.server.close()

    def install_signal_handlers(self) -> None:
        """SIGINT and SIGTERM stop the loop cleanly."""

        def stop(signum, _frame) -> None:
            log.info("sitl: %s, stopping", signal.Signals(signum).name)
            self.stop_event.set()

        signal.signal(signal.SIGINT, stop)
        signal.signal(signal.SIGTERM, stop)
