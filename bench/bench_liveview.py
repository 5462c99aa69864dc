"""Benchmark of the live view: what a Foxglove viewer costs the gcs, and what a stuck one does.

Three ``gcs up`` runs of the default mission (57 agents), one after the other, each serving its
live view on a loopback port:

* ``none``: nobody connects;
* ``viewer``: one viewer (the tests' WebSocket client, ``tests/foxglove_client.py``) subscribes
  to every channel and reads all it is sent;
* ``stuck``: one viewer subscribes to every channel and then reads nothing.

For each it measures the gcs process's own CPU (not its children's) and memory over a window
of coverage, from outside (psutil), and takes the fleet's setpoint figures from ``gcs up``'s
summary. Goal (issue 19): with one viewer the gcs's CPU grows by at most 5 % of a core; a stuck
viewer never blocks the gcs (its setpoints and the gcs's CPU stay as without it, and its memory
does not grow without bound).

Run: ``python -m bench.bench_liveview [--coverage-s S] [--window-s W] [--json PATH]``; about
three minutes.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))  # the viewer: the tests' client, from outside the gcs

from foxglove_client import Viewer  # noqa: E402

MODES = ("none", "viewer", "stuck")
#: The issue's bound: the gcs's CPU with one viewer over without, in cores.
GOAL_VIEWER_CORES = 0.05


def progress(text: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Lines:
    """gcs up's stderr, read on a thread."""

    def __init__(self, stream) -> None:
        self.text: list[str] = []
        self._t = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._t.start()

    def _read(self, stream) -> None:
        for line in stream:
            self.text.append(line)

    def wait_for(self, pattern: str, proc: subprocess.Popen, timeout_s: float) -> re.Match:
        deadline = time.time() + timeout_s
        seen = 0
        while time.time() < deadline:
            while seen < len(self.text):
                m = re.search(pattern, self.text[seen])
                seen += 1
                if m:
                    return m
            if proc.poll() is not None:
                raise SystemExit("bench_liveview: gcs up ended early:\n" + "".join(self.text[-30:]))
            time.sleep(0.1)
        raise SystemExit(f"bench_liveview: no {pattern!r} from gcs up in {timeout_s} s")


def _viewer_thread(url: str, mode: str, stop: threading.Event, out: dict) -> threading.Thread:
    async def go() -> None:
        async with Viewer(url) as v:
            await v.pump(1.0)  # subscribes to every channel advertised
            if mode == "viewer":
                while not stop.is_set():
                    await v.pump(0.5)
            else:  # reads nothing: the server's queue for it fills
                while not stop.is_set():
                    await asyncio.sleep(0.1)
                await v.pump(1.0)
            got = v.got
            out["messages"] = sum(len(m) for m in got.messages.values())
            out["bytes"] = sum(len(d) for m in got.messages.values() for _, d in m)
            out["channels_subscribed"] = len(got.channels)
            out["closed_by_server"] = v.closed

    t = threading.Thread(target=lambda: asyncio.run(go()), daemon=True)
    t.start()
    return t


def run_one(mode: str, coverage_s: float, window_s: float, tmp: Path) -> dict:
    port = _free_port()
    out_json = tmp / f"up-{mode}.json"
    cmd = [sys.executable, "-m", "gcs", "up", "--until", str(coverage_s), "--foxglove", f"127.0.0.1:{port}"]
    cmd += ["--json", str(out_json)]
    progress(f"{mode}: running {' '.join(cmd[1:])}")
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines = _Lines(proc.stderr)
    viewer: dict = {}
    stop = threading.Event()
    thread = None
    try:
        url = lines.wait_for(r"live view on (ws://\S+)", proc, 60).group(1)
        if mode != "none":
            thread = _viewer_thread(url, mode, stop, viewer)
        lines.wait_for(r"stage flying\s+phase coverage", proc, 180)
        time.sleep(3.0)
        gcs = psutil.Process(proc.pid)
        c0, w0, m0 = sum(gcs.cpu_times()[:2]), time.monotonic(), gcs.memory_info().rss
        time.sleep(window_s)
        c1, w1, m1 = sum(gcs.cpu_times()[:2]), time.monotonic(), gcs.memory_info().rss
        stop.set()
        if thread is not None:
            thread.join(30)
        if proc.wait(300) != 0:
            raise SystemExit("bench_liveview: gcs up failed:\n" + "".join(lines.text[-30:]))
    finally:
        stop.set()
        if proc.poll() is None:
            proc.terminate()
            proc.wait(60)
    doc = json.loads(out_json.read_text())
    b = doc["processes"]["bridges"]
    progress(f"{mode}: gcs {(c1 - c0) / (w1 - w0):.3f} cores over {w1 - w0:.0f} s")
    return {
        "mode": mode,
        "gcs_cores": round((c1 - c0) / (w1 - w0), 4),
        "window_s": round(w1 - w0, 1),
        "gcs_rss_mb_start": round(m0 / 1e6, 1),
        "gcs_rss_mb_end": round(m1 / 1e6, 1),
        "setpoint_rate_hz_median": b.get("setpoint_rate_hz_median"),
        "missed_ticks_pct": b.get("missed_pct"),
        "latency_p99_ms": b.get("latency_ms_p99"),
        "converged_0p1_s": doc["flight"].get("converged_0p1_s"),
        "viewer": viewer,
    }


def report(doc: dict) -> list[str]:
    runs = {r["mode"]: r for r in doc["runs"]}
    base = runs.get("none")
    lines = [
        f"`gcs up` of the default mission, {doc['coverage_s']:.0f} s of coverage per run; the gcs process's own CPU "
        f"over {doc['window_s']:.0f} s of coverage (psutil, from outside), one run per mode, back to back.",
        "",
        "| viewer | gcs CPU | over no viewer | gcs RSS start → end | setpoints, missed | messages the viewer got | disconnected by the server |",
        "|---|---|---|---|---|---|---|",
    ]
    for mode in MODES:
        r = runs.get(mode)
        if r is None:
            continue
        delta = (
            ""
            if base is None or mode == "none"
            else f"{(r['gcs_cores'] - base['gcs_cores']) * 100:+.1f} % of a core"
        )
        v = r["viewer"]
        got = "" if not v else f"{v['messages']:,} ({v['bytes'] / 1e6:.1f} MB)"
        closed = "" if not v else ("yes" if v.get("closed_by_server") else "no")
        lines.append(
            f"| {mode} | {r['gcs_cores']:.3f} cores | {delta} | {r['gcs_rss_mb_start']:.0f} → {r['gcs_rss_mb_end']:.0f} MB | "
            f"{r['setpoint_rate_hz_median']} Hz, {r['missed_ticks_pct']} % | {got} | {closed} |"
        )
    if base is not None and "viewer" in runs:
        d = runs["viewer"]["gcs_cores"] - base["gcs_cores"]
        ok = d <= GOAL_VIEWER_CORES
        lines += [
            "",
            f"One viewer: the gcs's CPU {d * 100:+.1f} % of a core (goal ≤ +5 %): {'PASS' if ok else 'MISS'}.",
        ]
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--coverage-s", type=float, default=35.0, help="seconds of coverage per run")
    parser.add_argument("--window-s", type=float, default=20.0, help="wall seconds of the CPU window")
    parser.add_argument("--modes", default=",".join(MODES), help=f"comma-separated, of {', '.join(MODES)}")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    args = parser.parse_args(argv)
    modes = [m for m in args.modes.split(",") if m]
    if set(modes) - set(MODES):
        parser.error(f"--modes takes {', '.join(MODES)}")
    with tempfile.TemporaryDirectory(prefix="bench-liveview-") as tmp:
        runs = [run_one(m, args.coverage_s, args.window_s, Path(tmp)) for m in modes]
    doc = {"coverage_s": args.coverage_s, "window_s": args.window_s, "runs": runs}
    print("\n".join(report(doc)), flush=True)
    if args.json:
        args.json.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
