"""A Foxglove WebSocket protocol client for the tests, written from the protocol's
specification, not foxglove-sdk's code. It offers the subprotocol foxglove.websocket.v1 and
its successor foxglove.sdk.v1 (the same messages; foxglove-sdk 0.30 accepts only the latter,
answering the former alone with HTTP 400): the server's JSON text
frames (serverInfo, advertise, unadvertise, ...), a subscribe by channel id, and its binary
frames (opcode 0x01 message data: uint32 subscription id, uint64 log time ns, payload; 0x02
time: uint64 ns), little-endian. A background thread receives into lists."""

from __future__ import annotations

import base64
import json
import struct
import threading
import time
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ('foxglove.websocket.v1', 'foxglove.sdk.v1')
MESSAGE_DATA, TIME = 0x01, 0x02


class FoxgloveClient:
    """Connected to ``url``; ``channels`` by topic once advertised; ``received`` per topic:
    (log time ns, payload bytes), in arrival order."""

    def __init__(self, url: str, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while True:                # the server may still be starting
            try:
                self.ws: ClientConnection = connect(url, subprotocols=list(SUBPROTOCOLS),
                                                    open_timeout=2, compression=None,
                                                    proxy=None, max_size=None, legacy=True)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.subprotocol = self.ws.subprotocol
        self.server_info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}
        self.received: dict[str, list[tuple[int, bytes]]] = {}
        self.times: list[int] = []
        self._subs: dict[int, str] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._receive, daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    self._control(json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    sub, log_time = struct.unpack_from('<IQ', frame, 1)
                    with self._lock:
                        topic = self._subs.get(sub)
                        if topic is not None:
                            self.received[topic].append((log_time, bytes(frame[13:])))
                elif frame[0] == TIME:
                    self.times.append(struct.unpack_from('<Q', frame, 1)[0])
        except ConnectionClosed:
            pass

    def _control(self, msg: dict[str, Any]) -> None:
        with self._lock:
            if msg.get('op') == 'serverInfo':
                self.server_info = msg
            elif msg.get('op') == 'advertise':
                for ch in msg['channels']:
                    self.channels[ch['topic']] = ch
            elif msg.get('op') == 'unadvertise':
                gone = set(msg['channelIds'])
                self.channels = {t: ch for t, ch in self.channels.items() if ch['id'] not in gone}

    def wait_for(self, topics: list[str], timeout: float = 10.0) -> None:
        """Until every topic in ``topics`` is advertised."""
        deadline = time.monotonic() + timeout
        while not all(t in self.channels for t in topics):
            if time.monotonic() > deadline:
                raise TimeoutError(f'not advertised: {sorted(set(topics) - set(self.channels))}'
                                   f' (have {sorted(self.channels)})')
            time.sleep(0.02)

    def subscribe(self, topics: list[str]) -> None:
        with self._lock:
            subs = []
            for topic in topics:
                sub = len(self._subs) + 1
                self._subs[sub] = topic
                self.received.setdefault(topic, [])
                subs.append({'id': sub, 'channelId': self.channels[topic]['id']})
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    def json_messages(self, topic: str) -> list[dict[str, Any]]:
        with self._lock:
            return [json.loads(p) for _, p in self.received.get(topic, [])]

    def payloads(self, topic: str) -> list[bytes]:
        with self._lock:
            return [p for _, p in self.received.get(topic, [])]

    def schema_bytes(self, topic: str) -> bytes:
        """The channel's schema as advertised: base64 for a binary schema encoding."""
        ch = self.channels[topic]
        text = ch['schema']
        return base64.b64decode(text) if ch.get('schemaEncoding') == 'protobuf' else text.encode()

    def wait_closed(self, timeout: float | None = None) -> None:
        """Until the server closes the connection (or ``timeout``)."""
        self._thread.join(timeout)

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5)
