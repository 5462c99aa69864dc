"""``gcs drill``: a fault drill on a live fleet — the faults of a fleet's life, one after the
other, each judged on what matters after it: was the fleet safe, is the flight log complete up
to the fault and readable, and did the fleet converge again once the fault ended.

This module is the command: its options, the run of the faults asked for, the results table
and the ``covernet.drill/1`` document. The fleet under drill and the faults themselves are
:mod:`gcs.faultdrill`'s.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

from fleet.fleetfile import load
from gcs import report
from gcs.console import on_signals
from gcs.faultdrill import FAULTS, Drill, DrillError, FaultResult, Watch  # noqa: F401  (Watch: re-exported)
from gcs.up import busy_ports


def cmd_drill(args: argparse.Namespace) -> int:
    """``gcs drill``: bring the fleet up, run ``--faults`` in order, land it; print the table and
    with ``--json`` write the results. Returns 0 when every fault passed, else 1."""
    fleet = load(args.fleet)
    faults = args.faults
    busy = busy_ports(fleet)
    if busy:
        print(f"gcs drill: error: {busy} (is another fleet running?)", file=sys.stderr)
        return 1
    out_dir = args.out or Path(tempfile.mkdtemp(prefix="covernet-drill-logs-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    stop = threading.Event()
    on_signals(stop.set)
    started = time.monotonic()

    def say(text: str) -> None:
        print(f"[{time.monotonic() - started:6.1f} s] {text}", file=sys.stderr, flush=True)

    drill = Drill(fleet, out_dir, stop, say)
    results: list[FaultResult] = []
    setup_error = ""
    try:
        say(f"bringing the fleet up; flight logs in {out_dir}")
        drill.bring_up()
        for name in faults:
            say(f"fault: {name}")
            res = drill.run_fault(name)
            results.append(res)
            say(
                f"  {'OK ' if res.ok else 'FAIL'} {res.detail}; detected {_s(res.detected_s)}, converged again "
                f"{_s(res.recovered_s)}, closest approach {_m(res.min_separation_m)}, lowest {_m(res.min_altitude_m)}"
                + (f"; {res.error}" if res.error else "")
            )
            if res.error and not drill.near_plan(drill.status()):
                break  # the fleet is not in a state to drill on
    except DrillError as exc:
        setup_error = str(exc)
        say(f"error: {exc}")
    finally:
        say("landing the fleet")
        drill.close()
    final = (
        drill.log_check(drill.gcs_logs[-1], None) if drill.gcs_logs and drill.gcs_logs[-1].exists() else {}
    )
    doc = {
        "format": "covernet.drill/1",
        "fleet": fleet.name,
        "agents": fleet.network.n_agents,
        "error": setup_error,
        "faults": [r.__dict__ for r in results],
        "final_log": final,
        "wall_s": round(time.monotonic() - started, 1),
    }
    if args.json:
        report.write_json(doc, args.json)
    print(_table(results), file=sys.stderr)
    if final:
        print(
            f"last flight log {final['file']}: complete {final.get('complete')}, {final.get('messages')} messages",
            file=sys.stderr,
        )
    passed = not setup_error and len(results) == len(faults) and all(r.ok for r in results)
    return 0 if passed else 1


def _s(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f} s"


def _m(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f} m"


def _table(results: list[FaultResult]) -> str:
    lines = [
        f"{'fault':<9} {'ok':<4} {'detected':>9} {'converged':>10} {'closest':>8} {'lowest':>8}  log up to fault"
    ]
    for r in results:
        log = "-" if not r.log else ("yes" if r.log.get("readable") and r.log.get("up_to_fault") else "NO")
        lines.append(
            f"{r.fault:<9} {'yes' if r.ok else 'NO':<4} {_s(r.detected_s):>9} {_s(r.recovered_s):>10} "
            f"{_m(r.min_separation_m):>8} {_m(r.min_altitude_m):>8}  {log}"
        )
    return "\n".join(lines)


def _faults(text: str) -> list[str]:
    names = [x.strip() for x in text.split(",") if x.strip()]
    bad = [x for x in names if x not in FAULTS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"faults are {', '.join(FAULTS)} (got {text!r})")
    return names


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``drill`` subcommand to ``sub``."""
    p = sub.add_parser(
        "drill",
        help="fault drill: break a live fleet on purpose and judge each recovery",
        description=(
            "Bring the fleet up (as gcs up), then inject faults one after the other — a killed bridge, gcs and router, "
            "a silent vehicle, lossy and slow links — and judge each: fleet safe (closest approach, lowest altitude, "
            "from the agents' own states), flight log readable up to the fault, fleet converged again. "
            "Exit 0 when every fault passes."
        ),
    )
    p.add_argument("--fleet", type=Path, default=None, help="fleet file (TOML); default deploy/fleet.toml")
    p.add_argument(
        "--faults",
        type=_faults,
        default=list(FAULTS),
        help=f"comma-separated, in order (default {','.join(FAULTS)})",
    )
    p.add_argument("--out", type=Path, default=None, help="directory for the gcs's flight logs")
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    p.set_defaults(func=cmd_drill)
