"""The default mission on many random maps (covernet/mapgen.py, every family, seeded): the plan
that the separation can reach against Algorithm 1's own, and the dry run with the separation
against the law alone on the same maps.

For each map: ``gcs plan``'s plan (placement) and Algorithm 1's (none), whether Algorithm 1's
keeps the distance (feasible), both locational costs, the followers pushed and blocked; then a
dry run of ``--duration-s`` with the separation (the mission's) and one with the law alone, on
ArduCopter-shaped vehicles (``gcs simulate``'s default): closest approach (horizontal, at one
level), time to 0.1 m of its plan (stays below after), final error. Prints the distribution
and a table by family.

    python -m bench.bench_maps [--maps 200] [--jobs 2] [--duration-s 60] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

from covernet import metrics, placement
from covernet.mapgen import FAMILIES, map_suite
from covernet.zones import planar
from fleet.fleetfile import load
from gcs import report
from gcs.mission import fly, plan_for

FIRST_SEED = 1000
#: Locational costs under this (m²) are nil: every target has an agent on it.
COST_FLOOR = 1e-6


def fly_map(args: tuple[int, int, float, str | None]) -> dict:
    """One map (the ``index``-th of the suite of ``count``): its plans and both dry runs."""
    index, count, duration_s, fleet_path = args
    fleet = load(fleet_path)
    m = fleet.mission
    targets = map_suite(count, m.boundary[:, :2], m.core[:2], first_seed=FIRST_SEED)[index]
    ours = plan_for(fleet, targets)
    own = plan_for(fleet, targets, keep_clear=False)
    clear_m = m.separation.min_m + m.separation.margin_m
    pts = planar(targets.positions, m.dim)

    def closest_pair(p) -> float:
        return report.closest_pairs(p.desired_positions[:, :2], 0.0)[0]

    row: dict = {
        "map": targets.name,
        "family": targets.name.rsplit("-", 1)[0],
        "targets": len(targets),
        "feasible": closest_pair(own) >= clear_m,
        "plan_min_pair_m": closest_pair(ours),
        "own_min_pair_m": closest_pair(own),
        "pushed": int((ours.placement == placement.PLACED_PUSHED).sum()),
        "blocked": int((ours.placement == placement.PLACED_BLOCKED).sum()),
        "cost": metrics.locational_cost(ours.desired_positions[:, : m.dim], pts, targets.intensity),
        "own_cost": metrics.locational_cost(own.desired_positions[:, : m.dim], pts, targets.intensity),
    }
    for key, the_plan in (("sep", ours), ("law", own)):
        started = time.perf_counter()
        flight = fly(fleet, targets, duration_s, law_alone=key == "law")
        err = metrics.max_error(flight.positions, the_plan.desired_positions)
        row[key] = {
            "closest_m": metrics.min_separation(flight.t_s, flight.positions, horizontal=True).distance_m,
            "settle_0p1_s": metrics.settle_time(flight.t_s, err, 0.1),
            "final_m": float(err[-1]),
            "wall_s": time.perf_counter() - started,
        }
    return row


def summarize(rows: list[dict], duration_s: float) -> dict:
    """The distribution over the maps."""

    def times(key: str) -> list[float]:
        return [r[key]["settle_0p1_s"] for r in rows]

    def settled(key: str, within_s: float) -> float:
        return float(np.mean([t is not None and t <= within_s for t in times(key)]))

    def median_s(key: str) -> float | None:
        # maps that never settle count as the flight's length (a lower bound)
        vals = [duration_s if t is None else t for t in times(key)]
        return float(np.median(vals)) if vals else None

    def worst_s(key: str) -> float | None:
        vals = [t for t in times(key) if t is not None]
        return max(vals) if vals and len(vals) == len(rows) else None

    closest = np.array([r["sep"]["closest_m"] for r in rows])
    feasible = [r for r in rows if r["feasible"]]
    # a ratio where Algorithm 1's cost is not nil (a sparse map can put an agent on every target)
    ratio = np.array([r["cost"] / r["own_cost"] for r in rows if r["own_cost"] > COST_FLOOR])
    ratio_f = np.array([r["cost"] / r["own_cost"] for r in feasible if r["own_cost"] > COST_FLOOR])
    return {
        "maps": len(rows),
        "closest_min_m": float(closest.min()),
        "closest_p1_m": float(np.percentile(closest, 1)),
        "law_closest_min_m": float(min(r["law"]["closest_m"] for r in rows)),
        "law_closest_p1_m": float(np.percentile([r["law"]["closest_m"] for r in rows], 1)),
        "below_1m": int((closest < 1.0).sum()),
        "settled_20_s": settled("sep", 20.0),
        "settled_30_s": settled("sep", 30.0),
        "settled_60_s": settled("sep", duration_s),
        "law_settled_20_s": settled("law", 20.0),
        "law_settled_30_s": settled("law", 30.0),
        "law_settled_60_s": settled("law", duration_s),
        "median_s": median_s("sep"),
        "law_median_s": median_s("law"),
        "worst_s": worst_s("sep"),
        "law_worst_s": worst_s("law"),
        "feasible_maps": len(feasible),
        "cost_ratio_feasible_max": float(ratio_f.max()) if len(ratio_f) else None,
        "cost_ratio_median": float(np.median(ratio)) if len(ratio) else None,
        "cost_ratio_max": float(ratio.max()) if len(ratio) else None,
        "cost_extra_max": float(max(r["cost"] - r["own_cost"] for r in rows)),
        "feasible_unchanged": int(sum(r["cost"] == r["own_cost"] for r in feasible)),
        "blocked_maps": int(sum(r["blocked"] > 0 for r in rows)),
        "pushed_median": float(np.median([r["pushed"] for r in rows])),
    }


def by_family(rows: list[dict], duration_s: float) -> dict:
    return {
        f: summarize([r for r in rows if r["family"] == f], duration_s)
        for f in FAMILIES
        if any(r["family"] == f for r in rows)
    }


def _s(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f} s"


def print_report(doc: dict) -> None:
    s = doc["summary"]
    print(
        f"{s['maps']} maps, {doc['duration_s']:.0f} s dry runs, the default mission ({doc['agents']} agents)"
    )
    print(
        f"closest approach with the separation: min {s['closest_min_m']:.3f} m, 1st percentile {s['closest_p1_m']:.3f} m, "
        f"{s['below_1m']} map(s) under 1.0 m (the law alone: min {s['law_closest_min_m']:.3f} m, 1st percentile {s['law_closest_p1_m']:.3f} m)"
    )
    print(
        f"settled to 0.1 m of the plan within 20 / 30 / {doc['duration_s']:.0f} s: "
        f"{s['settled_20_s']:.0%} / {s['settled_30_s']:.0%} / {s['settled_60_s']:.0%} "
        f"(the law alone: {s['law_settled_20_s']:.0%} / {s['law_settled_30_s']:.0%} / {s['law_settled_60_s']:.0%})"
    )
    print(
        f"time to 0.1 m: median {_s(s['median_s'])}, worst {_s(s['worst_s'])} "
        f"(the law alone: median {_s(s['law_median_s'])}, worst {_s(s['law_worst_s'])}); "
        f"ratio of medians {s['median_s'] / s['law_median_s']:.2f}"
    )
    print(
        f"Algorithm 1's own plan keeps {doc['clear_m']:g} m on {s['feasible_maps']} of {s['maps']} maps, and the plan is "
        f"Algorithm 1's on {s['feasible_unchanged']} of them (cost ratio at most {s['cost_ratio_feasible_max']}); over all "
        f"maps the cost ratio is {s['cost_ratio_median']:.3f} (median), {s['cost_ratio_max']:.3f} at worst (at most "
        f"{s['cost_extra_max']:.3f} m² more); {s['blocked_maps']} map(s) with a zone too small for the distance (blocked)"
    )
    print()
    print(
        f"{'family':10} {'maps':>4} {'closest min':>11} {'settled 30 s':>12} {'median':>8} {'law median':>10} {'feasible':>8} {'cost ratio':>10} {'blocked':>7}"
    )
    for fam, f in doc["families"].items():
        print(
            f"{fam:10} {f['maps']:>4} {f['closest_min_m']:>9.3f} m {f['settled_30_s']:>12.0%} {_s(f['median_s']):>8} "
            f"{_s(f['law_median_s']):>10} {f['feasible_maps']:>8} {f['cost_ratio_median'] or 0:>10.3f} {f['blocked_maps']:>7}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", type=int, default=200, help="how many maps (default 200)")
    ap.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--duration-s", type=float, default=60.0, help="each dry run's length (default 60 s)")
    ap.add_argument("--fleet", default=None, help="fleet file (default: the built-in mission)")
    ap.add_argument("--json", type=Path, default=None, help="write every map's row and the summary")
    args = ap.parse_args(argv)
    fleet = load(args.fleet)
    started = time.monotonic()
    work = [(i, args.maps, args.duration_s, args.fleet) for i in range(args.maps)]
    rows: list[dict] = []
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        for row in pool.imap(fly_map, work):
            rows.append(row)
            print(
                f"[{len(rows):>3}/{args.maps}] {row['map']:14} closest {row['sep']['closest_m']:.3f} m, "
                f"0.1 m at {_s(row['sep']['settle_0p1_s'])} (law alone {_s(row['law']['settle_0p1_s'])}), "
                f"pushed {row['pushed']}, blocked {row['blocked']}",
                file=sys.stderr,
                flush=True,
            )
    sep = fleet.mission.separation
    doc = {
        "maps": args.maps,
        "duration_s": args.duration_s,
        "agents": fleet.network.n_agents,
        "clear_m": sep.min_m + sep.margin_m,
        "summary": summarize(rows, args.duration_s),
        "families": by_family(rows, args.duration_s),
        "rows": rows,
        "wall_s": time.monotonic() - started,
    }
    print_report(doc)
    if args.json:
        args.json.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
