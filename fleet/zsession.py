"""Zenoh sessions as every covernet process opens them: a client of the fleet's router,
multicast scouting off, loopback by default.

A client's first connection must succeed (zenoh raises otherwise), so :func:`open_client`
retries until the router answers or the deadline passes; after that zenoh reconnects by itself
when the router restarts.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from fleet.codecs import MAX_PAYLOAD
from fleet.errors import FleetError

log = logging.getLogger(__name__)


class ZenohUnavailableError(FleetError):
    """The router did not answer in time."""


def _limits(conf: zenoh.Config) -> zenoh.Config:
    """Multicast scouting off, and no message larger than a payload any decoder takes (Zenoh
    would reassemble up to 1 GiB for one hostile put or query)."""
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/rx/max_message_size", str(MAX_PAYLOAD))
    return conf


def client_config(router: str, config_path: Path | None = None, shared_memory: bool = True) -> zenoh.Config:
    """A client configuration: ``config_path`` (a JSON5 file) if given, else the router endpoint.

    Multicast scouting is always switched off (the fleet never relies on it). ``shared_memory``
    False keeps Zenoh's shared memory out of the session: a peer on the same host then sends it
    copies, as one on another host always does, instead of mapping its 16 MiB pool into this
    process (a bridge on a companion computer never shares a host with the sitl or the gcs).
    """
    if config_path is not None:
        conf = zenoh.Config.from_file(str(config_path))
    else:
        conf = zenoh.Config.from_json5(json.dumps({"mode": "client", "connect": {"endpoints": [router]}}))
    if not shared_memory:
        conf.insert_json5("transport/shared_memory/enabled", "false")
    return _limits(conf)


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    """``--zenoh CONFIG``: this process's own Zenoh client config (a TLS certificate of its own,
    see deploy/README.md), over the fleet file's ``[zenoh] config``."""
    parser.add_argument(
        "--zenoh",
        type=Path,
        default=None,
        metavar="CONFIG",
        help="Zenoh client config (JSON5, e.g. with this host's TLS certificate); "
        "default: the fleet file's [zenoh] config, else a client of its router",
    )


def router_config(listen: list[str], config_path: Path | None = None) -> zenoh.Config:
    """A router configuration listening on ``listen`` (loopback by default in the fleet file)."""
    if config_path is not None:
        conf = zenoh.Config.from_file(str(config_path))
    else:
        doc: dict[str, Any] = {"mode": "router", "listen": {"endpoints": listen}}
        conf = zenoh.Config.from_json5(json.dumps(doc))
    return _limits(conf)


def open_client(
    router: str,
    config_path: Path | None = None,
    timeout_s: float = 30.0,
    should_stop: Callable[[], bool] | None = None,
    shared_memory: bool = True,
) -> zenoh.Session:
    """Open a client session, waiting for the router.

    Args:
        router: the router's endpoint, e.g. ``tcp/127.0.0.1:7447``.
        config_path: a full JSON5 config (TLS, access control) instead of the endpoint.
        timeout_s: how long to keep trying.
        should_stop: polled between attempts; True gives up at once (Ctrl-C).
        shared_memory: see :func:`client_config`.

    Raises:
        ZenohUnavailableError: no router answered within ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    delay = 0.1
    warned = False
    while True:
        try:
            return zenoh.open(client_config(router, config_path, shared_memory))
        except zenoh.ZError as exc:
            if time.monotonic() >= deadline or (should_stop is not None and should_stop()):
                raise ZenohUnavailableError(
                    f"no Zenoh router answered at {router} within {timeout_s:.0f} s ({exc})"
                ) from None
            if not warned:
                log.info("waiting for the Zenoh router at %s", router)
                warned = True
            time.sleep(delay)
            delay = min(delay * 2, 1.0)
