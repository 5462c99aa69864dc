"""The processes a command starts (``gcs up``, ``gcs drill``): started, watched, and stopped by
PID on exit, error or Ctrl-C, with what each used.

A running child's CPU and resident set come from psutil; a stopped child's CPU is its own
``wait4`` resource usage, exact. The peak resident set is the largest psutil saw: it is sampled
whenever the supervisor looks at its children (every second or two while ``gcs up`` flies, and
just before a stop). ``wait4``'s ``ru_maxrss`` cannot serve: Linux carries the parent's peak
over the fork and exec into it.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import psutil

#: How often a stop looks whether its children have exited, seconds.
_POLL_S = 0.02


@dataclass
class Child:
    """One started process: its kind (``sitl``, ``agent-bridge``...), name (its log file) and
    its resource usage once reaped."""

    kind: str
    name: str
    proc: subprocess.Popen
    usage: resource.struct_rusage | None = None
    #: the largest resident set seen, bytes
    peak_rss_b: int = 0
    handle: psutil.Process | None = None

    def sample(self) -> psutil.Process | None:
        """The running child's psutil handle, its resident set sampled (None once gone)."""
        if self.usage is not None or self.proc.returncode is not None:
            return None
        try:
            if self.handle is None:
                self.handle = psutil.Process(self.proc.pid)
            self.peak_rss_b = max(self.peak_rss_b, self.handle.memory_info().rss)
        except psutil.Error:
            return None
        return self.handle


class Supervisor:
    """The processes one command starts, each logging to ``<log_dir>/<name>.log``.

    Args:
        log_dir: folder of the children's logs.
    """

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.children: list[Child] = []

    def start(self, kind: str, name: str, args: list[str], nice: int = 0) -> subprocess.Popen:
        """Start ``python <args>`` in its own session (a Ctrl-C reaches it only through us),
        at ``nice`` niceness."""
        with (self.log_dir / f"{name}.log").open("wb") as log_file:
            proc = subprocess.Popen(
                [sys.executable, *args],
                stdout=log_file,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=(lambda: os.nice(nice)) if nice else None,
            )
        self.children.append(Child(kind, name, proc))
        return proc

    def names(self) -> list[str]:
        return [c.name for c in self.children]

    def _reap(self, child: Child) -> bool:
        """Whether the child has exited; reaps it with its resource usage if it just did."""
        if child.proc.returncode is not None:
            return True
        try:
            pid, status, usage = os.wait4(child.proc.pid, os.WNOHANG)
        except ChildProcessError:  # reaped elsewhere (Popen.wait): its usage is gone
            return child.proc.poll() is not None
        if pid == 0:
            return False
        child.proc.returncode = os.waitstatus_to_exitcode(status)
        child.usage = usage
        return True

    def dead(self) -> list[str]:
        """The names of the children that have exited (the others' resident sets are sampled)."""
        out = []
        for c in self.children:
            if self._reap(c):
                out.append(c.name)
            else:
                c.sample()
        return out

    def cpu_seconds(self) -> float:
        """CPU seconds every child has used so far, plus this process's."""
        total = sum(os.times()[:2])
        for c in self.children:
            if c.usage is not None:
                total += c.usage.ru_utime + c.usage.ru_stime
                continue
            handle = c.sample()
            try:
                t = handle.cpu_times() if handle is not None else None
            except psutil.Error:
                t = None
            if t is not None:
                total += t.user + t.system
        return total

    def stop(self, timeout_s: float = 10.0) -> None:
        """SIGTERM every running child, last started first; SIGKILL those still running after
        ``timeout_s``. Every child is reaped by its PID."""
        for c in reversed(self.children):
            c.sample()
            if not self._reap(c):
                c.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        waiting = [c for c in self.children if not self._reap(c)]
        while waiting and time.monotonic() < deadline:
            time.sleep(_POLL_S)
            waiting = [c for c in waiting if not self._reap(c)]
        for c in waiting:
            c.proc.kill()
        end = time.monotonic() + 5.0
        while waiting and time.monotonic() < end:
            time.sleep(_POLL_S)
            waiting = [c for c in waiting if not self._reap(c)]

    def resources(self) -> dict[str, dict[str, float]]:
        """CPU seconds and peak resident set per kind of child: ``processes``, ``cpu_s``,
        ``peak_rss_mb_max`` (the largest one) and ``peak_rss_mb_total`` (their sum). The CPU
        is exact for the children stopped so far; a running child counts with its CPU now."""
        out: dict[str, dict[str, float]] = {}
        for c in self.children:
            handle = c.sample()
            if c.usage is not None:
                cpu = c.usage.ru_utime + c.usage.ru_stime
            elif handle is not None:
                try:
                    t = handle.cpu_times()
                except psutil.Error:
                    continue
                cpu = t.user + t.system
            else:
                continue
            rss_mb = c.peak_rss_b / 2**20
            entry = out.setdefault(
                c.kind, {"processes": 0, "cpu_s": 0.0, "peak_rss_mb_max": 0.0, "peak_rss_mb_total": 0.0}
            )
            entry["processes"] += 1
            entry["cpu_s"] = round(entry["cpu_s"] + cpu, 2)
            entry["peak_rss_mb_max"] = round(max(entry["peak_rss_mb_max"], rss_mb), 1)
            entry["peak_rss_mb_total"] = round(entry["peak_rss_mb_total"] + rss_mb, 1)
        return out


def own_resources() -> dict[str, float]:
    """This process in the shape of one :meth:`Supervisor.resources` entry."""
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    cpu = sum(os.times()[:2])
    return {
        "processes": 1,
        "cpu_s": round(cpu, 2),
        "peak_rss_mb_max": round(rss_mb, 1),
        "peak_rss_mb_total": round(rss_mb, 1),
    }
