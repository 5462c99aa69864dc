"""A small Foxglove WebSocket protocol client (``websockets``) for the tests: what a viewer does.

It speaks the protocol as written (ws-protocol's spec; it offers the subprotocols
``foxglove.sdk.v1``, which the SDK's servers require, and the legacy ``foxglove.websocket.v1``):
JSON text frames for ``serverInfo``, ``advertise``, ``subscribe``, ``advertiseServices``,
``serviceCallFailure``, ``playbackState``; binary frames for message data (opcode 1), time
(opcode 2), service call responses (opcode 3) and, sent, service call requests (opcode 2).
Nothing of ``gcs`` is imported: it checks the server from outside.
"""

from __future__ import annotations

import asyncio
import json
import struct
from dataclasses import dataclass, field
from typing import Any

import websockets

#: the SDK 0.30 accepts only the first; older servers the second
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
OP_MESSAGE_DATA = 0x01
OP_TIME = 0x02
OP_SERVICE_RESPONSE = 0x03
OP_CLIENT_SERVICE_REQUEST = 0x02


@dataclass
class Received:
    """What a session saw."""

    server_info: dict | None = None
    channels: dict[int, dict] = field(default_factory=dict)  # channel id -> advertisement
    services: dict[str, dict] = field(default_factory=dict)  # name -> advertisement
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)  # topic -> (t_ns, data)
    times_ns: list[int] = field(default_factory=list)
    playback_states: list[dict] = field(default_factory=list)
    service_responses: dict[int, tuple[str, bytes]] = field(default_factory=dict)  # call id -> (enc, data)
    service_failures: dict[int, str] = field(default_factory=dict)
    others: list[dict] = field(default_factory=list)

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, ()))

    def decoded(self, topic: str) -> list[Any]:
        return [json.loads(data) for _, data in self.messages.get(topic, ())]


class Viewer:
    """One connection. Use :meth:`run` from synchronous tests."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.got = Received()
        self._subs: dict[int, int] = {}  # subscription id -> channel id
        self._next_sub = 1
        self._next_call = 1
        self._ws: Any = None
        #: the server closed the connection
        self.closed = False

    async def __aenter__(self) -> Viewer:
        self._ws = await websockets.connect(
            self.url, subprotocols=SUBPROTOCOLS, max_size=None, open_timeout=10
        )
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self._ws.close()

    async def pump(
        self, seconds: float, *, subscribe_all: bool = True, topics: set[str] | None = None
    ) -> None:
        """Read for ``seconds``, subscribing to every channel advertised (or those in ``topics``)."""
        loop = asyncio.get_running_loop()
        end = loop.time() + seconds
        while (left := end - loop.time()) > 0:
            try:
                frame = await asyncio.wait_for(self._ws.recv(), timeout=left)
            except TimeoutError:
                break
            except websockets.ConnectionClosed:
                self.closed = True
                break
            await self._handle(frame, subscribe_all, topics)

    async def call(self, service: str, request: dict, timeout_s: float = 10.0) -> tuple[str, Any]:
        """Call a service: ``("ok", decoded response)`` or ``("failed", message)``."""
        sid = self.got.services[service]["id"]
        call_id = self._next_call
        self._next_call += 1
        enc = b"json"
        body = json.dumps(request).encode()
        await self._ws.send(
            struct.pack("<BIII", OP_CLIENT_SERVICE_REQUEST, sid, call_id, len(enc)) + enc + body
        )
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while call_id not in self.got.service_responses and call_id not in self.got.service_failures:
            left = end - loop.time()
            if left <= 0:
                raise TimeoutError(f"no answer to {service} in {timeout_s} s")
            frame = await asyncio.wait_for(self._ws.recv(), timeout=left)
            await self._handle(frame, False, None)
        if call_id in self.got.service_failures:
            return "failed", self.got.service_failures[call_id]
        _, data = self.got.service_responses[call_id]
        return "ok", json.loads(data)

    async def send_json(self, doc: dict) -> None:
        await self._ws.send(json.dumps(doc))

    async def _handle(self, frame: Any, subscribe_all: bool, topics: set[str] | None) -> None:
        got = self.got
        if isinstance(frame, bytes):
            op = frame[0]
            if op == OP_MESSAGE_DATA:
                sub, t_ns = struct.unpack_from("<IQ", frame, 1)
                ch = got.channels.get(self._subs.get(sub, -1))
                if ch is not None:
                    got.messages.setdefault(ch["topic"], []).append((t_ns, bytes(frame[13:])))
            elif op == OP_TIME:
                got.times_ns.append(struct.unpack_from("<Q", frame, 1)[0])
            elif op == OP_SERVICE_RESPONSE:
                _sid, call_id, n = struct.unpack_from("<III", frame, 1)
                enc = frame[13 : 13 + n].decode()
                got.service_responses[call_id] = (enc, bytes(frame[13 + n :]))
            return
        doc = json.loads(frame)
        op = doc.get("op")
        if op == "serverInfo":
            got.server_info = doc
        elif op == "advertise":
            new = []
            for ch in doc["channels"]:
                got.channels[ch["id"]] = ch
                if subscribe_all and (topics is None or ch["topic"] in topics):
                    new.append(ch["id"])
            if new:
                subs = []
                for cid in new:
                    self._subs[self._next_sub] = cid
                    subs.append({"id": self._next_sub, "channelId": cid})
                    self._next_sub += 1
                await self.send_json({"op": "subscribe", "subscriptions": subs})
        elif op == "advertiseServices":
            for s in doc["services"]:
                got.services[s["name"]] = s
        elif op == "serviceCallFailure":
            got.service_failures[doc["callId"]] = doc.get("message", "")
        elif op == "playbackState":
            got.playback_states.append(doc)
        else:
            got.others.append(doc)


def watch(url: str, seconds: float, topics: set[str] | None = None) -> Received:
    """Connect, subscribe to everything (or ``topics``), read for ``seconds``, and disconnect."""

    async def go() -> Received:
        async with Viewer(url) as v:
            await v.pump(seconds, topics=topics)
            return v.got

    return asyncio.run(go())
