"""``gcs log serve``: a recorded flight (live or dry run, whole or cut short) served over the
Foxglove WebSocket protocol, with its time range, so that Foxglove's playback bar works.

:class:`LogPlayer` holds the log's messages in log-time order and paces them at a speed; it
answers Foxglove's playback requests (play, pause, speed, seek). It waits, paused at the start,
until a viewer subscribes, then plays: a client that never touches the playback bar still gets
the whole flight. After a seek the last message of every latched topic (mission, plan, targets,
static scenes) at or before the new time is sent again, so the view is whole wherever it starts.
"""

from __future__ import annotations

import argparse
import bisect
import logging
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs.liveview import FIRST_VIEWER_GRACE_S, LATCHED_TOPICS, LiveView, LiveViewError, open_live_view

log = logging.getLogger(__name__)

#: The longest sleep between two messages, so that requests are answered promptly.
MAX_SLEEP_S = 0.1
#: How often the player tells the viewers the log time while it plays, log-time ns.
TIME_BROADCAST_NS = 50_000_000


@dataclass(frozen=True)
class ServedLog:
    """A log's messages in log-time order: ``times_ns`` (sorted), ``topics`` and ``data`` by
    index; ``channels``: topic -> (schema name, schema encoding, schema bytes, message
    encoding, metadata)."""

    times_ns: list[int]
    topics: list[str]
    data: list[bytes]
    channels: dict[str, tuple[str, str, bytes, str, dict[str, str]]]
    warning: str | None

    @property
    def range_ns(self) -> tuple[int, int]:
        return (self.times_ns[0], self.times_ns[-1]) if self.times_ns else (0, 0)


def load_served(path: Path, progress: bool = True) -> ServedLog:
    """Every message of a log, sorted by log time (stable: file order among equal times).

    Raises:
        gcs.logread.LogError: not a readable log, or one with no message.
    """
    from gcs.logread import LogError, LogScan

    scan = LogScan(Path(path), progress=progress)
    rows = [(e.log_time_ns, k, e.topic, e.data) for k, e in enumerate(scan)]
    if not rows:
        raise LogError(f"{path}: the log holds no message to serve")
    rows.sort(key=lambda r: (r[0], r[1]))
    channels: dict[str, tuple[str, str, bytes, str, dict[str, str]]] = {}
    for ch in scan.channels.values():
        sc = scan.schemas.get(ch.schema_id)
        channels[ch.topic] = (
            sc.name if sc else "",
            sc.encoding if sc else "",
            bytes(sc.data) if sc else b"",
            ch.message_encoding,
            dict(ch.metadata),
        )
    return ServedLog(
        [r[0] for r in rows], [r[2] for r in rows], [r[3] for r in rows], channels, scan.warning()
    )


class LogPlayer:
    """Plays a :class:`ServedLog` into a :class:`LiveView` at ``speed`` (log seconds per wall
    second), from the start, once or over and over (``loop``). Thread-safe: the server's thread
    calls :meth:`on_playback_control_request` and :meth:`on_subscribe`, :meth:`run` plays."""

    def __init__(self, served: ServedLog, speed: float = 1.0, loop: bool = False) -> None:
        if not speed > 0:
            raise ValueError(f"--speed must be above 0 (got {speed})")
        self.served = served
        self.speed = float(speed)
        self.loop = loop
        self.view: LiveView | None = None
        self._lock = threading.Lock()
        self._index = 0
        self._t_ns = served.range_ns[0]
        self._status = "waiting"  # waiting (for a viewer), playing, paused, ended
        self._first_viewer_at: float | None = None
        self._played_to_end = 0
        self._resend_latched = False
        self._last_time_broadcast = -TIME_BROADCAST_NS

    # --------------------------------------------------------------------- the server's calls

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            if self._first_viewer_at is None:
                self._first_viewer_at = time.monotonic()

    def on_playback_control_request(self, request: Any) -> Any:
        from foxglove.websocket import PlaybackCommand

        with self._lock:
            did_seek = request.seek_time is not None
            if did_seek:
                self._seek(int(request.seek_time))
            if request.playback_speed and request.playback_speed > 0:
                self.speed = float(request.playback_speed)
            if request.playback_command == PlaybackCommand.Play:
                if self._status == "ended":
                    self._seek(self.served.range_ns[0])
                self._status = "playing"
            elif request.playback_command == PlaybackCommand.Pause:
                self._status = "paused"
            return self._state(did_seek, request.request_id)

    # ---------------------------------------------------------------------------- playing

    @property
    def times_played_through(self) -> int:
        """How many times the player reached the end of the log."""
        return self._played_to_end

    def run(self, view: LiveView, stop: threading.Event, once: bool = False) -> None:
        """Play until ``stop`` is set (or, with ``once``, until the end is reached)."""
        self.view = view
        for topic, (name, enc, data, msg_enc, meta) in self.served.channels.items():
            view.advertise(topic, name, data, meta, schema_encoding=enc, message_encoding=msg_enc)
        wall_ref = time.monotonic()
        log_ref = self._t_ns
        while not stop.is_set():
            with self._lock:
                if self._status == "waiting":
                    if (
                        self._first_viewer_at is not None
                        and time.monotonic() - self._first_viewer_at >= FIRST_VIEWER_GRACE_S
                    ):
                        self._status = "playing"
                        self._resend_latched = True
                if self._status != "playing":
                    wall_ref, log_ref = time.monotonic(), self._t_ns
                    sleep_s = MAX_SLEEP_S
                else:
                    if self._resend_latched:
                        self._resend_latched = False
                        self._latched_before(self._index)
                        wall_ref, log_ref = time.monotonic(), self._t_ns
                    sleep_s = self._play_due(wall_ref, log_ref)
                    if sleep_s is None:  # the end
                        self._played_to_end += 1
                        if self.loop:
                            self._seek(self.served.range_ns[0])
                            wall_ref, log_ref = time.monotonic(), self._t_ns
                            sleep_s = 0.0
                        else:
                            self._status = "ended"
                            view.server.broadcast_playback_state(self._state(False, None))
                            if once:
                                return
                            sleep_s = MAX_SLEEP_S
            if sleep_s > 0:
                stop.wait(min(sleep_s, MAX_SLEEP_S))

    def _play_due(self, wall_ref: float, log_ref: int) -> float | None:
        """Send every message due by now; the wall seconds until the next one (None: the end)."""
        served, view = self.served, self.view
        assert view is not None
        now_ns = log_ref + int((time.monotonic() - wall_ref) * self.speed * 1e9)
        times = served.times_ns
        k = self._index
        while k < len(times) and times[k] <= now_ns:
            view.write(served.topics[k], times[k], served.data[k])
            k += 1
        self._index = k
        if k >= len(times):
            self._t_ns = served.range_ns[1]
            view.broadcast_time(self._t_ns)
            return None
        self._t_ns = max(self._t_ns, min(now_ns, times[k]))
        if (
            self._t_ns - self._last_time_broadcast >= TIME_BROADCAST_NS
            or self._t_ns < self._last_time_broadcast
        ):
            self._last_time_broadcast = self._t_ns
            view.broadcast_time(self._t_ns)
        return (times[k] - now_ns) / 1e9 / self.speed

    def _seek(self, t_ns: int) -> None:
        lo, hi = self.served.range_ns
        t = min(max(int(t_ns), lo), hi)
        self._index = bisect.bisect_left(self.served.times_ns, t)
        self._t_ns = t
        if self._status == "ended":
            self._status = "paused"
        self._resend_latched = True

    def _latched_before(self, index: int) -> None:
        """Send again the newest message of every latched topic before ``index``."""
        served, view = self.served, self.view
        assert view is not None
        want = {t for t in served.channels if t in LATCHED_TOPICS}
        for k in range(index - 1, -1, -1):
            if not want:
                break
            topic = served.topics[k]
            if topic in want:
                want.discard(topic)
                view.write(topic, served.times_ns[k], served.data[k])

    def _state(self, did_seek: bool, request_id: str | None) -> Any:
        from foxglove.websocket import PlaybackState, PlaybackStatus

        status = {
            "playing": PlaybackStatus.Playing,
            "ended": PlaybackStatus.Ended,
        }.get(self._status, PlaybackStatus.Paused)
        return PlaybackState(
            status=status,
            current_time=int(self._t_ns),
            playback_speed=float(self.speed),
            did_seek=did_seek,
            request_id=request_id,
        )


def serve(path: Path, args: argparse.Namespace, prog: str, *, once: bool = False, quiet: bool = False) -> int:
    """Serve the log at ``path`` where ``args.foxglove`` says, at ``args.speed`` (``args.loop``),
    until Ctrl-C (``once``: until its end); what ``gcs log serve`` and ``gcs simulate
    --foxglove`` run. Returns the exit code (2: bad input, 1: the server cannot start)."""
    from gcs.console import on_signals

    if args.foxglove is None:
        print(f"{prog}: error: --foxglove off leaves nothing to serve", file=sys.stderr)
        return 2
    served = load_served(path, progress=not quiet)
    if served.warning:
        print(served.warning, file=sys.stderr)
    loop = bool(getattr(args, "loop", False))
    player = LogPlayer(served, args.speed, loop)
    try:
        view = open_live_view(
            args,
            name=f"covernet log {Path(path).name}",
            playback_range_ns=served.range_ns,
            listener=player,
            prog=prog,
            optional_default=False,
        )
    except LiveViewError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    assert view is not None
    lo, hi = served.range_ns
    print(
        f"{prog}: {len(served.times_ns)} messages on {len(served.channels)} channels, "
        f"log time {lo / 1e9:.2f}-{hi / 1e9:.2f} s, at {args.speed:g}x{' in a loop' if loop else ''}; "
        f"it plays when a viewer subscribes ({'until its end' if once else 'Ctrl-C stops'})",
        file=sys.stderr,
        flush=True,
    )
    stop = threading.Event()
    on_signals(stop.set)
    try:
        player.run(view, stop, once=once)
    finally:
        view.close()
    if not quiet:
        print(f"{prog}: played through {player.times_played_through} time(s)", file=sys.stderr)
    return 0
