"""What every benchmark script shares: progress lines, timing samples and their summary, the
machine it ran on, a memory cap, and the formatting of figures."""

from __future__ import annotations

import datetime as dt
import math
import os
import platform
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import osqp
import scipy

_STARTED = time.perf_counter()


def progress(message: str) -> None:
    """A progress line on stderr, stamped with the seconds since the script started."""
    print(f"[{time.perf_counter() - _STARTED:7.1f} s] {message}", file=sys.stderr, flush=True)


def verdict(value: float | None, limit: float | None) -> str:
    """ "PASS" if ``value < limit``, "MISS" otherwise, "" when there is no goal."""
    if limit is None:
        return ""
    return "PASS" if value is not None and value < limit else "MISS"


def time_calls(
    call: Callable[[int], object], repeats: int, warm_up: Callable[[], object] | None
) -> list[float]:
    """Seconds of each of ``repeats`` calls ``call(k)``, after one warm-up.

    Args:
        call: the timed work; ``k`` is the repeat number (to pick precomputed inputs).
        repeats: timed calls.
        warm_up: the untimed first call; None: ``call(repeats)`` (inputs need ``repeats + 1``).
    """
    if warm_up is None:
        call(repeats)
    else:
        warm_up()
    out = []
    for k in range(repeats):
        t0 = time.perf_counter()
        call(k)
        out.append(time.perf_counter() - t0)
    return out


def summary(samples: list[float]) -> dict:
    """Median, mean, min, max and p90 of timing samples, seconds."""
    ordered = sorted(samples)
    return {
        "n": len(samples),
        "median_s": statistics.median(ordered),
        "mean_s": statistics.fmean(ordered),
        "min_s": ordered[0],
        "max_s": ordered[-1],
        "p90_s": ordered[min(len(ordered) - 1, math.ceil(0.9 * len(ordered)) - 1)],
    }


def machine_info() -> dict:
    """Platform, CPU model, cores, interpreter and library versions, date."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "date": dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "platform": platform.platform(),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "osqp": osqp.__version__,
    }


def cap_memory(gigabytes: float) -> str:
    """Cap this process's address space so that an oversized allocation raises MemoryError.

    Returns:
        A description of the cap for the report.
    """
    try:
        import resource
    except ImportError:
        return "none (no resource module)"
    limit = int(gigabytes * 2**30)
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    return f"{limit / 2**30:.1f} GiB address space"


def default_memory_gb() -> float:
    """80 % of the memory available at the start (16 GiB if it cannot be read): other processes
    may hold the rest, and the kernel's OOM killer would end the whole run."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return 0.8 * int(line.split()[1]) / 2**20
    except OSError:
        pass
    return 16.0


def format_seconds(seconds: float) -> str:
    """A duration in the unit that suits it: "12.3 ms", "4.56 s"."""
    if seconds >= 1.0:
        return f"{seconds:.3g} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.3g} ms"
    return f"{seconds * 1e6:.3g} µs"


def format_value(value: float | None) -> str:
    """Three significant figures, thousands separated; "-" for None."""
    if value is None:
        return "-"
    if value >= 1000:
        return f"{value:,.0f}"
    if value >= 100:
        return f"{value:.0f}"
    if value >= 10:
        return f"{value:.1f}"
    if value >= 1:
        return f"{value:.2f}"
    return f"{value:.3g}"


def stop_process(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """Stop a child by its PID: SIGTERM, then SIGKILL if it is still running after ``timeout_s``."""
    if proc.poll() is not None:
        return
    os.kill(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout_s)
