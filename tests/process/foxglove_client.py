"""A minimal Foxglove WebSocket protocol client, for tests.

Written from the protocol's specification (foxglove/ws-protocol docs/spec.md), independently of
the server's SDK. It offers the subprotocols the Foxglove app offers: ``foxglove.sdk.v1``
(which servers built on the Foxglove SDK, ours and foxglove_bridge 3.x, require) and the
original ``foxglove.websocket.v1``; both frame messages the same way: JSON text
frames ``serverInfo``, ``advertise``, ``unadvertise``, ``status`` from the server and
``subscribe``/``unsubscribe`` from the client; binary frames from the server: opcode 1
(message data: uint32 subscription id, uint64 log time [ns], payload), opcode 2 (time: uint64
[ns]), all little endian.
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

from .conftest import POLL, wait_until

SUBPROTOCOLS = ('foxglove.sdk.v1', 'foxglove.websocket.v1')
_MESSAGE_DATA = 1
_TIME = 2
_HEAD = struct.Struct('<BIQ')
_TIME_FRAME = struct.Struct('<BQ')


@dataclass
class Received:
    """What the client has seen so far."""

    server_info: dict[str, Any] | None = None
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: topic -> [(log time [ns], payload), ...]
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    times: list[int] = field(default_factory=list)
    statuses: list[dict[str, Any]] = field(default_factory=list)


class FoxgloveClient:
    """Connects to ``url`` (use as a context manager), records what arrives, subscribes to
    topics by name."""

    def __init__(self, url: str, timeout: float = 10.0) -> None:
        self.url = url
        self.timeout = timeout
        self.got = Received()
        self._subscriptions: dict[int, str] = {}
        self._next_id = 1
        self._ws: ClientConnection | None = None

    def __enter__(self) -> FoxgloveClient:
        self._ws = connect(
            self.url,
            subprotocols=[Subprotocol(p) for p in SUBPROTOCOLS],
            open_timeout=self.timeout,
            max_size=None,
        ).__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.ws.close()

    @property
    def ws(self) -> ClientConnection:
        assert self._ws is not None, 'use the client in a with block'
        return self._ws

    @property
    def subprotocol(self) -> str | None:
        return self.ws.subprotocol

    def pump(self, seconds: float) -> None:
        """Receive for up to ``seconds``."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            except ConnectionClosed:
                return
            self._handle(frame)

    def wait_for(self, predicate: Callable[[], Any], timeout: float, what: str) -> Any:
        """Read frames until `predicate()` is truthy and return its value; fail naming `what`."""
        return wait_until(predicate, timeout, what, partial(self.pump, POLL))

    def subscribe(self, topic: str) -> None:
        channel = self.got.channels[topic]
        sub_id = self._next_id
        self._next_id += 1
        self._subscriptions[sub_id] = topic
        self.got.messages.setdefault(topic, [])
        self.ws.send(
            json.dumps(
                {'op': 'subscribe', 'subscriptions': [{'id': sub_id, 'channelId': channel['id']}]}
            )
        )

    def _handle(self, frame: str | bytes) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            op = msg.get('op')
            if op == 'serverInfo':
                self.got.server_info = msg
            elif op == 'advertise':
                for channel in msg['channels']:
                    self.got.channels[channel['topic']] = channel
            elif op == 'unadvertise':
                gone = set(msg['channelIds'])
                self.got.channels = {
                    t: c for t, c in self.got.channels.items() if c['id'] not in gone
                }
            elif op == 'status':
                self.got.statuses.append(msg)
            return
        if frame[0] == _MESSAGE_DATA:
            _, sub_id, stamp = _HEAD.unpack_from(frame)
            topic = self._subscriptions.get(sub_id)
            if topic is not None:
                self.got.messages[topic].append((stamp, bytes(frame[_HEAD.size :])))
        elif frame[0] == _TIME:
            self.got.times.append(_TIME_FRAME.unpack_from(frame)[1])
