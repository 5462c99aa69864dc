"""MAVLink 2 signing keys: read from a secret file, never written in the fleet file.

A key file holds the fleet's 32-byte secret as 64 hexadecimal digits (whitespace ignored),
e.g. made with ``python -c "import secrets; print(secrets.token_hex(32))" > fleet.key`` and
kept readable by the fleet's user only. Every link of the fleet (gcs, bridges, vehicles)
signs with it; unsigned or wrongly signed packets, and replays (a signature timestamp not
newer than the last one seen on that stream), are refused and counted.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from fleet.errors import FleetError

KEY_BYTES = 32


class SigningKeyError(FleetError):
    """A key file that cannot be used."""


def read_key_file(path: str | Path) -> bytes:
    """The 32-byte key in ``path``.

    Raises:
        SigningKeyError: the file is missing, unreadable, or does not hold 64 hex digits.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else "not a text file"
        raise SigningKeyError(f"{path}: cannot read the signing key ({reason})") from None
    try:
        key = bytes.fromhex("".join(text.split()))
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise SigningKeyError(
            f"{path}: a signing key file holds {KEY_BYTES} bytes as {2 * KEY_BYTES} hex digits"
        )
    return key


def world_readable(path: str | Path) -> bool:
    """Whether others than the owner may read the key file (worth a warning)."""
    try:
        return bool(os.stat(path).st_mode & (stat.S_IRGRP | stat.S_IROTH))
    except OSError:
        return False
