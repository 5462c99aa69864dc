"""The process supervisor of gcs up and gcs drill, on real child processes."""

from __future__ import annotations

import time
from pathlib import Path

from gcs.supervisor import Supervisor, own_resources

#: Burns about 0.3 s of CPU, touches 80 MB, then waits to be stopped.
_WORKER = (
    "import time\n"
    "end = time.process_time() + 0.3\n"
    "while time.process_time() < end: pass\n"
    "block = bytearray(80 * 2**20)\n"
    "for i in range(0, len(block), 4096): block[i] = 1\n"
    "print('ready', flush=True)\n"
    "time.sleep(60)\n"
)
_STUBBORN = "import signal, time\nsignal.signal(signal.SIGTERM, signal.SIG_IGN)\nprint('ready', flush=True)\ntime.sleep(60)\n"


def _wait_ready(log: Path, timeout_s: float = 20.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if log.exists() and b"ready" in log.read_bytes():
            return
        time.sleep(0.02)
    raise AssertionError(f"{log} never said ready")


def test_usage_of_stopped_children_is_exact_and_kept_per_kind(tmp_path: Path) -> None:
    sup = Supervisor(tmp_path)
    try:
        a = sup.start("worker", "w-1", ["-c", _WORKER])
        sup.start("worker", "w-2", ["-c", _WORKER])
        sup.start("quick", "q-1", ["-c", "print('ready')"])
        _wait_ready(tmp_path / "w-1.log")
        _wait_ready(tmp_path / "w-2.log")
        time.sleep(0.3)
        assert sup.dead() == ["q-1"]
        assert sup.cpu_seconds() >= 0.5  # both workers, running, seen through psutil
        running = sup.resources()["worker"]
        assert running["processes"] == 2 and running["peak_rss_mb_max"] >= 80
    finally:
        sup.stop(timeout_s=5.0)
    assert a.returncode is not None and all(c.proc.returncode is not None for c in sup.children)
    got = sup.resources()
    assert got["worker"]["processes"] == 2
    assert got["worker"]["cpu_s"] >= 0.5
    assert got["worker"]["peak_rss_mb_max"] >= 80
    assert got["worker"]["peak_rss_mb_total"] >= 160
    assert got["quick"]["processes"] == 1 and got["quick"]["peak_rss_mb_max"] < 80


def test_a_child_ignoring_sigterm_is_killed_after_the_timeout(tmp_path: Path) -> None:
    sup = Supervisor(tmp_path)
    proc = sup.start("stubborn", "s", ["-c", _STUBBORN])
    _wait_ready(tmp_path / "s.log")
    started = time.monotonic()
    sup.stop(timeout_s=0.5)
    assert proc.returncode == -9
    assert time.monotonic() - started < 5.0
    assert sup.dead() == ["s"]


def test_own_resources_has_the_shape_of_a_kind() -> None:
    own = own_resources()
    assert own["processes"] == 1 and own["cpu_s"] > 0 and own["peak_rss_mb_max"] > 10
