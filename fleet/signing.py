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
#: A key file is 64 hex digits and some whitespace: anything larger is not one (/dev/zero).
MAX_KEY_FILE_BYTES = 4096


class SigningKeyError(FleetError):
    """A key file that cannot be used."""


def read_key_file(path: str | Path) -> bytes:
    """The 32-byte key in ``path`` (at most ``MAX_KEY_FILE_BYTES`` of it are read).

    Raises:
        SigningKeyError: the file is missing, unreadable, too large, or does not hold 64 hex
            digits.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            raw = f.read(MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise SigningKeyError(f"{path}: cannot read the signing key ({exc.strerror or exc})") from None
    if len(raw) > MAX_KEY_FILE_BYTES:
        raise SigningKeyError(f"{path}: not a signing key file (over {MAX_KEY_FILE_BYTES} bytes)")
    try:
        text = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise SigningKeyError(f"{path}: cannot read the signing key (not a text file)") from None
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
