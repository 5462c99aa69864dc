"""The live view: a Foxglove WebSocket server fed by the same writes as the flight log.

Foxglove (desktop or web) connects with "Open connection → Foxglove WebSocket →
ws://127.0.0.1:8765". :class:`LiveView` is a sink of :class:`gcs.recorder.FlightRecorder`: every
message the recorder writes to the MCAP file is handed here too, already encoded, with the same
topic, schema and log time, so the live view and the log cannot disagree. Channels are
advertised on first use; a message is passed to the server only while a viewer subscribes to
its channel (:meth:`LiveView.wants`), so a gcs with no viewer pays nothing for it.

A slow or stuck viewer never blocks the gcs: the SDK (``foxglove-sdk``) keeps at most
``backlog`` outgoing messages per client and drops the oldest, and it disconnects a client whose
control queue fills. The last message of each *latched* topic (the mission, the plan, the
targets, the static scenes) is sent again when a viewer subscribes to it, so a viewer that joins
mid-flight sees them at once.

Operator commands (``hold``, ``resume``, ``land``, ``rtl``) are Foxglove services whose handler
is the caller's (the ground station's command queue, the very code ``gcs cmd`` runs).
"""

from __future__ import annotations

import argparse
import json
import logging
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

#: Where the live view listens unless told otherwise (loopback only).
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_ENDPOINT = f"{DEFAULT_HOST}:{DEFAULT_PORT}"
#: Outgoing messages kept per viewer before the oldest is dropped (the default mission sends
#: about 1,500 a second with every channel subscribed: about 2 s).
DEFAULT_BACKLOG = 4096
#: Topics whose last message a new subscriber gets at once.
LATCHED_TOPICS = frozenset(
    {"/mission", "/ground_truth/plan", "/ground_truth/targets", "/scene/mission", "/scene/ground_truth"}
)
#: Once a viewer subscribed, how long a player waits for its other subscriptions before it
#: sends anything (a served log, a streamed dry run), wall seconds.
FIRST_VIEWER_GRACE_S = 0.5
#: The operator commands served as Foxglove services.
SERVICE_VERBS = ("hold", "resume", "land", "rtl")
#: The channel of the ground station's status document (``gcs status --json``), live only.
STATUS_TOPIC = "/gcs/status"
STATUS_SCHEMA = "covernet.GcsStatus"

_SCHEMA_ENCODING = "jsonschema"
_MESSAGE_ENCODING = "json"
_SERVICE_REQUEST_SCHEMA = {
    "title": "covernet.CommandRequest",
    "description": "An operator command needs no arguments: send {}.",
    "type": "object",
    "properties": {},
}
_SERVICE_RESPONSE_SCHEMA = {
    "title": "covernet.CommandResponse",
    "type": "object",
    "properties": {
        "ok": {"type": "boolean"},
        "phase": {"type": "string", "description": "the mission phase after the command"},
        "error": {"type": "string"},
    },
    "required": ["ok"],
}
_STATUS_SCHEMA = {
    "title": STATUS_SCHEMA,
    "description": "The ground station's fleet table, as gcs status --json prints it.",
    "type": "object",
}


@dataclass(frozen=True)
class Endpoint:
    """Where a live view listens: ``host`` (an address, or a name resolved by the server) and
    ``port`` (0: any free port; :attr:`LiveView.port` says which)."""

    host: str
    port: int

    def __str__(self) -> str:
        return f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"


def parse_endpoint(text: str) -> Endpoint | None:
    """``--foxglove``'s value: ``HOST:PORT``, ``[IPv6]:PORT``, ``:PORT`` (loopback) or ``off``
    (None).

    Raises:
        ValueError: anything else, with a one-line reason.
    """
    value = text.strip()
    if value.lower() == "off":
        return None
    if value.startswith("["):
        host, sep, rest = value[1:].partition("]")
        if not sep or not rest.startswith(":"):
            raise ValueError(f"--foxglove takes HOST:PORT, [IPv6]:PORT or off (got {text!r})")
        port_text = rest[1:]
    else:
        host, sep, port_text = value.rpartition(":")
        if not sep:
            raise ValueError(f"--foxglove takes HOST:PORT, [IPv6]:PORT or off (got {text!r})")
        if ":" in host:
            raise ValueError(f"--foxglove: write an IPv6 address in brackets, e.g. [::1]:8765 (got {text!r})")
    host = host or DEFAULT_HOST
    if not port_text.isascii() or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ValueError(f"--foxglove: the port must be a number in 0..65535 (got {text!r})")
    return Endpoint(host, int(port_text))


def _endpoint_arg(text: str) -> Endpoint | None:
    try:
        return parse_endpoint(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--foxglove: ")) from None


def add_foxglove_arguments(parser: argparse.ArgumentParser, default: str | None = DEFAULT_ENDPOINT) -> None:
    """``--foxglove HOST:PORT|off`` and the TLS options of a command that serves a live view
    (``default`` None: off unless asked)."""
    parser.add_argument(
        "--foxglove",
        type=_endpoint_arg,
        default=None if default is None else parse_endpoint(default),
        metavar="HOST:PORT|off",
        help=(
            "serve the flight live over the Foxglove WebSocket protocol (Foxglove: Open connection → "
            f"Foxglove WebSocket → ws://HOST:PORT); default {default or 'off'}; loopback unless you give "
            "another address (then use TLS: see the README)"
        ),
    )
    parser.add_argument(
        "--foxglove-tls-cert",
        type=Path,
        default=None,
        metavar="PEM",
        help="serve wss:// with this X.509 certificate (PEM; with --foxglove-tls-key)",
    )
    parser.add_argument(
        "--foxglove-tls-key",
        type=Path,
        default=None,
        metavar="PEM",
        help="the certificate's PKCS#8 key (PEM)",
    )


class LiveViewError(ValueError):
    """The live view cannot start (a port in use, a bad address, unreadable TLS files)."""


#: A command handler: (verb) -> the answer ``{"ok": bool, "phase"?: str, "error"?: str}``.
CommandHandler = Callable[[str], dict]


class LiveView:
    """A Foxglove WebSocket server of one flight (live, or a served log).

    Args:
        endpoint: where to listen.
        name: the server's name, shown by Foxglove.
        services: the server can serve services (:meth:`serve_commands` adds them).
        playback_range_ns: ``(start, end)`` log times of a served log: Foxglove then shows a
            playback bar, and ``listener`` answers its requests.
        listener: a ``foxglove.websocket.ServerListener`` for playback requests (wrapped: this
            view also listens for subscriptions).
        tls_cert, tls_key: PEM files: serve ``wss://`` only.
        backlog: outgoing messages kept per viewer before the oldest is dropped.

    Raises:
        LiveViewError: the server cannot start; the message says why in one line.
    """

    def __init__(
        self,
        endpoint: Endpoint,
        *,
        name: str,
        services: bool = False,
        playback_range_ns: tuple[int, int] | None = None,
        listener: Any = None,
        tls_cert: Path | None = None,
        tls_key: Path | None = None,
        backlog: int = DEFAULT_BACKLOG,
    ) -> None:
        import foxglove
        from foxglove.websocket import Capability

        if (tls_cert is None) != (tls_key is None):
            raise LiveViewError("give both --foxglove-tls-cert and --foxglove-tls-key, or neither")
        cert = key = None
        if tls_cert is not None and tls_key is not None:
            try:
                cert, key = tls_cert.read_bytes(), tls_key.read_bytes()
            except OSError as exc:
                raise LiveViewError(f"cannot read the live view's TLS files: {exc}") from None
        self._foxglove = foxglove
        self.endpoint = endpoint
        self.tls = cert is not None
        self._ctx = foxglove.Context()
        self._lock = threading.Lock()
        self._channels: dict[str, Any] = {}
        self._latest: dict[str, tuple[bytes, int]] = {}
        self._resend: queue.SimpleQueue[str | None] = queue.SimpleQueue()
        self._commands: CommandHandler | None = None
        self._listener = _Listener(self, listener)
        self.sent = 0
        self.subscriptions = 0
        capabilities = [Capability.Time]
        if services:
            capabilities.append(Capability.Services)
        try:
            self._server = foxglove.start_server(
                name=name,
                host=endpoint.host,
                port=endpoint.port,
                capabilities=capabilities,
                server_listener=self._listener,
                supported_encodings=[_MESSAGE_ENCODING],
                context=self._ctx,
                playback_time_range=playback_range_ns,
                message_backlog_size=int(backlog),
                tls_cert=cert,
                tls_key=key,
            )
        except Exception as exc:  # the SDK raises its own error types for a busy port, a bad host
            raise LiveViewError(f"cannot serve the live view on {endpoint}: {exc}") from None
        self.port = int(self._server.port)
        self._closed = False
        self._resender = threading.Thread(target=self._resend_loop, name="liveview-latch", daemon=True)
        self._resender.start()

    @property
    def url(self) -> str:
        """The address a viewer opens, e.g. ``ws://127.0.0.1:8765``."""
        host = f"[{self.endpoint.host}]" if ":" in self.endpoint.host else self.endpoint.host
        return f"{'wss' if self.tls else 'ws'}://{host}:{self.port}"

    @property
    def server(self) -> Any:
        """The SDK's ``WebSocketServer`` (playback state and time broadcasts)."""
        return self._server

    def serve_commands(self, handler: CommandHandler) -> None:
        """Serve :data:`SERVICE_VERBS` as Foxglove services answered by ``handler`` (once; the
        view must have been made with ``services=True``). A refused command is a failed call
        with the reason."""
        if self._commands is not None:
            return
        self._commands = handler
        self._server.add_services([self._service(verb) for verb in SERVICE_VERBS])

    # ---------------------------------------------------------------------------- channels

    def advertise(
        self,
        topic: str,
        schema: str,
        schema_data: bytes,
        metadata: dict[str, str] | None = None,
        *,
        schema_encoding: str = _SCHEMA_ENCODING,
        message_encoding: str = _MESSAGE_ENCODING,
    ) -> None:
        """Advertise ``topic`` with the schema ``schema`` (its bytes; a JSON schema of JSON
        messages unless told) unless it is already."""
        if topic in self._channels:
            return
        with self._lock:
            if topic in self._channels:
                return
            fg = self._foxglove
            self._channels[topic] = fg.Channel(
                topic,
                schema=fg.Schema(name=schema, encoding=schema_encoding, data=schema_data),
                message_encoding=message_encoding,
                context=self._ctx,
                metadata=dict(metadata or {}),
            )

    def has_channel(self, topic: str) -> bool:
        """Whether ``topic`` is advertised."""
        return topic in self._channels

    def wants(self, topic: str) -> bool:
        """Whether a message on ``topic`` would reach anyone: the topic is not advertised yet
        (the first message advertises it), a viewer subscribes to it, or it is latched."""
        ch = self._channels.get(topic)
        return ch is None or topic in LATCHED_TOPICS or ch.has_sinks()

    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        """Log an encoded message on an advertised topic at log time ``t_ns`` (integer ns)."""
        ch = self._channels.get(topic)
        if ch is None:
            return
        t = max(0, int(t_ns))
        if topic in LATCHED_TOPICS:
            self._latest[topic] = (data, t)
        if ch.has_sinks():
            ch.log(data, log_time=t)
            self.sent += 1

    def broadcast_time(self, t_ns: int) -> None:
        """Tell the viewers the log time now (integer ns): Foxglove's clock follows it."""
        try:
            self._server.broadcast_time(max(0, int(t_ns)))
        except Exception:  # a stopped server
            pass

    def publish_status(self, status: dict) -> None:
        """The ground station's status document on :data:`STATUS_TOPIC`, if anyone watches it."""
        if not self.has_channel(STATUS_TOPIC):
            self.advertise(STATUS_TOPIC, STATUS_SCHEMA, json.dumps(_STATUS_SCHEMA).encode())
        if self._channels[STATUS_TOPIC].has_sinks():
            t_ns = round(float(status.get("sim_time_s") or 0.0) * 1e9)
            self._channels[STATUS_TOPIC].log(json.dumps(status).encode(), log_time=max(0, t_ns))
            self.sent += 1

    def stats(self) -> dict[str, int]:
        """``channels`` advertised, messages ``sent`` to the server, ``subscriptions`` seen."""
        return {"channels": len(self._channels), "sent": self.sent, "subscriptions": self.subscriptions}

    # --------------------------------------------------------------------------- lifecycle

    def close(self) -> None:
        """Stop the server (viewers are disconnected); idempotent."""
        if self._closed:
            return
        self._closed = True
        self._resend.put(None)
        try:
            self._server.stop()
        except Exception:
            log.debug("live view: stopping the server failed", exc_info=True)

    # ------------------------------------------------------------------------------ inside

    def _subscribed(self, topic: str) -> None:
        self.subscriptions += 1
        if topic in LATCHED_TOPICS:
            self._resend.put(topic)

    def _resend_loop(self) -> None:
        # off the server's callback thread: the subscription is in place once the callback returns
        while (topic := self._resend.get()) is not None:
            threading.Event().wait(0.05)
            latest = self._latest.get(topic)
            ch = self._channels.get(topic)
            if latest is not None and ch is not None and not self._closed:
                try:
                    ch.log(latest[0], log_time=latest[1])
                except Exception:
                    log.debug("live view: resending %s failed", topic, exc_info=True)

    def _service(self, verb: str) -> Any:
        fg = self._foxglove

        def schema(doc: dict) -> Any:
            return fg.MessageSchema(
                encoding=_MESSAGE_ENCODING,
                schema=fg.Schema(name=doc["title"], encoding=_SCHEMA_ENCODING, data=json.dumps(doc).encode()),
            )

        def handler(request: Any) -> bytes:
            assert self._commands is not None
            log.info("live view: client %s calls %s", getattr(request, "client_id", "?"), verb)
            answer = self._commands(verb)
            if not answer.get("ok"):
                raise RuntimeError(f"{verb} refused: {answer.get('error', 'no reason given')}")
            return json.dumps(answer).encode()

        return fg.Service(
            name=verb,
            schema=fg.ServiceSchema(
                name=f"covernet.{verb.capitalize()}",
                request=schema(_SERVICE_REQUEST_SCHEMA),
                response=schema(_SERVICE_RESPONSE_SCHEMA),
            ),
            handler=handler,
        )


class _Listener:
    """The server's listener: subscriptions (for latched topics), and playback requests passed
    to the caller's listener."""

    def __init__(self, view: LiveView, inner: Any) -> None:
        self._view = view
        self._inner = inner

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._view._subscribed(str(channel.topic))
        if self._inner is not None and hasattr(self._inner, "on_subscribe"):
            self._inner.on_subscribe(client, channel)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        if self._inner is not None and hasattr(self._inner, "on_unsubscribe"):
            self._inner.on_unsubscribe(client, channel)

    def on_playback_control_request(self, request: Any) -> Any:
        if self._inner is not None and hasattr(self._inner, "on_playback_control_request"):
            return self._inner.on_playback_control_request(request)
        return None


def open_live_view(
    args: argparse.Namespace,
    *,
    name: str,
    services: bool = False,
    prog: str = "gcs",
    optional_default: bool = True,
    **kwargs: Any,
) -> LiveView | None:
    """The live view ``args.foxglove`` asks for (None: off), announced on stderr.

    A busy default endpoint is a warning and no live view (``optional_default``): a flight does
    not fail for want of a viewer. An endpoint asked for that cannot be served is an error.

    Raises:
        LiveViewError: the endpoint asked for cannot be served.
    """
    import sys

    endpoint = getattr(args, "foxglove", None)
    if endpoint is None:
        return None
    try:
        view = LiveView(
            endpoint,
            name=name,
            services=services,
            tls_cert=getattr(args, "foxglove_tls_cert", None),
            tls_key=getattr(args, "foxglove_tls_key", None),
            **kwargs,
        )
    except LiveViewError as exc:
        if (
            optional_default
            and str(endpoint) == DEFAULT_ENDPOINT
            and getattr(args, "foxglove_tls_cert", None) is None
        ):
            print(
                f"{prog}: warning: {exc}; no live view (--foxglove HOST:PORT picks another)", file=sys.stderr
            )
            return None
        raise
    print(
        f"{prog}: live view on {view.url} (Foxglove: Open connection → Foxglove WebSocket → {view.url})",
        file=sys.stderr,
        flush=True,
    )
    return view
