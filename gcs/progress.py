"""Progress on stderr: a bar on a terminal, a line every tenth otherwise (logs stay readable)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Reports the fraction done of one long task.

    Args:
        label: what is being done.
        stream: where to write (stderr by default).
        enabled: False silences it (``--quiet``).
    """

    def __init__(self, label: str, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.started = time.monotonic()
        self._last_tenth = -1

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        fraction = min(max(fraction, 0.0), 1.0)
        elapsed = time.monotonic() - self.started
        if self.tty:
            width = 30
            filled = round(width * fraction)
            bar = "#" * filled + "." * (width - filled)
            self.stream.write(f"\r{self.label} [{bar}] {fraction * 100:5.1f}%  {elapsed:6.1f} s")
            self.stream.flush()
        else:
            tenth = int(fraction * 10)
            if tenth > self._last_tenth:
                self._last_tenth = tenth
                self.stream.write(f"{self.label}: {tenth * 10:3d}% ({elapsed:.1f} s)\n")
                self.stream.flush()

    def done(self, message: str = "") -> None:
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\r\033[K")
        elapsed = time.monotonic() - self.started
        self.stream.write(f"{self.label}: done in {elapsed:.2f} s{' - ' + message if message else ''}\n")
        self.stream.flush()
