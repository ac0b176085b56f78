"""A minimal Foxglove WebSocket client (protocol ``foxglove.sdk.v1``) for the live view's tests.

Speaks the protocol as the Foxglove app does: reads ``serverInfo`` and ``advertise``,
subscribes to channels, decodes the binary ``messageData`` frames (opcode 1: subscription id
u32, log time u64, payload), advertises a client channel and sends ``clientMessageData``
(opcode 1: channel id u32, payload). Synchronous wrappers over the ``websockets`` package.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
import json
import struct
import time
from typing import Any

import websockets

SUBPROTOCOL = 'foxglove.sdk.v1'


class FoxgloveClient:
    """One connection; every call runs the event loop until it is done."""

    def __init__(self, url: str, timeout: float = 20.0):
        self.loop = asyncio.new_event_loop()
        self.url = url
        self.server_info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}     # topic -> advertised channel
        self.statuses: list[dict[str, Any]] = []
        self.messages: list[tuple[str, int, bytes]] = []  # (topic, log time, payload)
        self._subs: dict[int, str] = {}
        self.ws = self._run(self._connect(timeout), timeout)

    def _run(self, coro: Any, timeout: float) -> Any:
        return self.loop.run_until_complete(asyncio.wait_for(coro, timeout))

    async def _connect(self, timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        while True:
            try:
                return await websockets.connect(self.url, subprotocols=[SUBPROTOCOL],
                                                max_size=None)
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.2)

    def _handle(self, frame: Any) -> None:
        if isinstance(frame, bytes):
            if frame[:1] == b'\x01':
                sub_id, log_time = struct.unpack_from('<IQ', frame, 1)
                topic = self._subs.get(sub_id)
                if topic is not None:
                    self.messages.append((topic, log_time, frame[13:]))
            return
        msg = json.loads(frame)
        op = msg.get('op')
        if op == 'serverInfo':
            self.server_info = msg
        elif op == 'advertise':
            for ch in msg['channels']:
                self.channels[ch['topic']] = ch
        elif op == 'status':
            self.statuses.append(msg)

    def pump(self, until: Callable[[], bool], timeout: float = 10.0) -> bool:
        """Read frames until ``until()`` holds or ``timeout`` s passed; returns ``until()``."""
        async def read() -> None:
            deadline = time.monotonic() + timeout
            while not until() and time.monotonic() < deadline:
                try:
                    frame = await asyncio.wait_for(self.ws.recv(), 0.2)
                except asyncio.TimeoutError:
                    continue
                self._handle(frame)
        self.loop.run_until_complete(read())
        return until()

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self._subs) + 1
            self._subs[sub_id] = topic
            subs.append({'id': sub_id, 'channelId': self.channels[topic]['id']})
        self._send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    def advertise(self, channel_id: int, topic: str, encoding: str,
                  schema_name: str = 'sensor_msgs/msg/JointState') -> None:
        self._send(json.dumps({'op': 'advertise', 'channels': [
            {'id': channel_id, 'topic': topic, 'encoding': encoding,
             'schemaName': schema_name}]}))

    def publish(self, channel_id: int, payload: bytes) -> None:
        self._send(b'\x01' + struct.pack('<I', channel_id) + payload)

    def send_raw(self, frame: bytes | str) -> None:
        self._send(frame)

    def _send(self, frame: bytes | str) -> None:
        self._run(self.ws.send(frame), 5.0)

    def close(self) -> None:
        try:
            self._run(self.ws.close(), 5.0)
        except Exception:
            pass
        tasks = asyncio.all_tasks(self.loop)     # the connection's keepalive
        for task in tasks:
            task.cancel()

        async def cancelled() -> None:
            await asyncio.gather(*tasks, return_exceptions=True)
        self.loop.run_until_complete(cancelled())
        self.loop.close()
