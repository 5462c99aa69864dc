"""How close vehicles come when the coverage law and the separation layer fly the sitl's own
vehicles (its physics and ArduCopter-style guided-target shaping), in process, with the
latencies of a live fleet: a control tick at the mission's rate, the position and proximity
readings it acts on a given age old, and the setpoint reaching the autopilot a given time later.

It is the live fleet without the network: it shows what the dynamics allow, apart from the
jitter of a loaded machine. Prints one row per target set and latency.

    python -m bench.bench_separation [--fleet F] [--latency-ms 0,100,200] [--shapes ...]
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from covernet import metrics
from covernet.fleetseparation import separate_fleet
from covernet.law import FleetLaw
from covernet.regeneration import Regenerator
from covernet.separation import clearance_of
from covernet.zones import TargetIndex, planar
from fleet.fleetfile import Fleet, builtin_for, load
from gcs.offline import make_plan
from sitl.autopilot import GUIDED
from sitl.simulator import FleetSim


def fly(
    fleet: Fleet,
    shape: str,
    latency_s: float,
    duration_s: float = 20.0,
    seed: int = 1,
    physics: str = "quad14",
) -> dict:
    """Take off, then fly the coverage law with separation through the sitl's vehicles.

    Args:
        latency_s: age of the readings a decision acts on plus the time its setpoint takes to
            reach the autopilot, seconds (split evenly between the two).

    Returns:
        ``min_separation_m`` (horizontal, ground truth at the physics rate), when and between
        whom, ``converged_0p5_s`` to the plan (None: not within the flight).
    """
    mission = fleet.mission
    targets = builtin_for(shape, mission, fleet.network, fleet.world.count, seed)
    the_plan, _ = make_plan(fleet, targets)
    sim = FleetSim(fleet, physics=physics, rate_hz=100.0)
    ap = sim.autopilot
    n = sim.n
    for v in range(n):
        pos = sim.dynamics.pos_m[v]
        ap.set_mode(v, GUIDED, pos)
        ap.arm(v, pos, float(sim.battery.voltage_v[v]), force=True)
        ap.takeoff(v, mission.altitude_m, pos)
    while ap.taking_off.any() and sim.time_s < 30.0:
        sim.step()
    dim = mission.dim
    pts = planar(targets.positions, dim)
    law = FleetLaw(
        fleet.network,
        TargetIndex(pts, targets.intensity),
        Regenerator(pts, targets.intensity, mission.regeneration_sigma_m, mission.regeneration_resolution),
        mission.epsilon,
        mission.centroid,
        None if mission.separation is None else clearance_of(mission.separation),
    )
    tick_s = 1.0 / mission.setpoint_rate_hz
    physics_per_tick = round(tick_s / sim.dt_s)
    sense_delay = round(latency_s / 2 / sim.dt_s)
    send_delay = round(latency_s / 2 / sim.dt_s)
    history: collections.deque = collections.deque(maxlen=sense_delay + 1)
    in_flight: collections.deque = collections.deque()
    leaders = fleet.network.leader_positions
    t_rec, p_rec = [], []
    steps = round(duration_s / sim.dt_s)
    for k in range(steps):
        dyn = sim.dynamics
        history.append((dyn.pos_m.copy(), dyn.vel_m_s.copy()))
        if k % physics_per_tick == 0:
            pos, vel = history[0]
            setpoints, *_ = law.decide(pos, leaders, vel)
            if mission.separation is not None:
                setpoints = separate_fleet(setpoints, pos, vel, mission.separation)
            in_flight.append((k + send_delay, setpoints))
        while in_flight and in_flight[0][0] <= k:
            _, sp = in_flight.popleft()
            for v in range(n):
                ap.guided_target(v, sp[v], None, None, None)
        sim.step()
        t_rec.append(k * sim.dt_s)
        p_rec.append(sim.dynamics.pos_m.copy())
    t = np.array(t_rec)
    p = np.array(p_rec)
    sep = metrics.min_separation(t, p, horizontal=True)
    err = metrics.max_error(p, the_plan.desired_positions)
    return {
        "min_separation_m": sep.distance_m,
        "at_s": sep.t_s,
        "pair": (sep.agent_a, sep.agent_b),
        "converged_0p5_s": metrics.settle_time(t, err, 0.5),
        "final_error_m": float(err[-1]),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--fleet", help="fleet file (default: the built-in default mission)")
    parser.add_argument("--latency-ms", default="0,100,200", help="comma-separated latencies, ms")
    parser.add_argument("--shapes", default="ellipse,circles,triangle", help="comma-separated target sets")
    parser.add_argument("--duration-s", type=float, default=20.0)
    parser.add_argument("--physics", default="quad14", choices=("quad14", "linear4"))
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a separation parameter, e.g. --set horizon_s=1.0",
    )
    parser.add_argument("--no-separation", action="store_true", help="the paper's law as written")
    parser.add_argument("--json", type=Path, help="also write the rows as JSON")
    args = parser.parse_args(argv)
    fleet = load(args.fleet)
    if args.no_separation:
        fleet = replace(fleet, mission=replace(fleet.mission, separation=None))
    if args.set and fleet.mission.separation is not None:
        changes = {k: float(v) for k, v in (s.split("=", 1) for s in args.set)}
        fleet = replace(
            fleet, mission=replace(fleet.mission, separation=replace(fleet.mission.separation, **changes))
        )
    print(
        f"{'targets':10} {'latency':>8} {'closest':>8} {'at':>6} {'pair':>9} {'0.5 m at':>9} {'final':>7} {'wall':>6}"
    )
    worst = math.inf
    rows = []
    for shape in args.shapes.split(","):
        for ms in (float(x) for x in args.latency_ms.split(",")):
            started = time.perf_counter()
            r = fly(fleet, shape, ms / 1000.0, args.duration_s, physics=args.physics)
            worst = min(worst, r["min_separation_m"])
            rows.append({"targets": shape, "latency_ms": ms, **r, "pair": list(r["pair"])})
            c5 = r["converged_0p5_s"]
            print(
                f"{shape:10} {ms:6.0f}ms {r['min_separation_m']:7.2f}m {r['at_s']:5.1f}s "
                f"{r['pair'][0]:>4}-{r['pair'][1]:<4} {('-' if c5 is None else f'{c5:.1f}s'):>9} "
                f"{r['final_error_m']:6.2f}m {time.perf_counter() - started:5.1f}s",
                flush=True,
            )
    print(f"closest of all: {worst:.2f} m")
    if args.json:
        sep = fleet.mission.separation
        doc = {
            "separation": None if sep is None else asdict(sep),
            "duration_s": args.duration_s,
            "rows": rows,
        }
        args.json.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
