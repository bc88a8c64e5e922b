"""The WebSocket hub: fan-out of server messages to every browser client.

Each message is serialised once; per client the hub prepends the connection's
`seq` and the send time. A slow client never slows the live loop: its queue is
bounded and, when full, the oldest telemetry (state, pose, prediction) is
dropped first; the `seq` gap tells the page.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from dataclasses import dataclass, field

from server.api_models import Role

log = logging.getLogger(__name__)

TELEMETRY_TYPES = frozenset({"robot_state", "pose", "prediction"})
MAX_QUEUED = 256


def _body(message) -> tuple[str, str]:
    """(type, JSON text without seq/server_time, starting after the opening brace)."""
    text = message.model_dump_json(exclude={"seq", "server_time"})
    return message.type, text[1:]


@dataclass(eq=False)
class HubClient:
    client_id: str
    role: Role
    _pending: deque = field(default_factory=deque)
    _wake: asyncio.Event = field(default_factory=asyncio.Event)
    seq: int = 0
    dropped: int = 0
    closed: bool = False

    def offer(self, kind: str, body: str) -> None:
        if len(self._pending) >= MAX_QUEUED:
            for i, (k, _) in enumerate(self._pending):
                if k in TELEMETRY_TYPES:
                    del self._pending[i]
                    break
            else:
                self._pending.popleft()
            self.dropped += 1
        self._pending.append((kind, body))
        self._wake.set()

    def frame(self, body: str) -> str:
        self.seq += 1
        return f'{{"seq":{self.seq},"server_time":{time.time():.6f},{body}'

    async def next_text(self) -> str:
        while not self._pending:
            self._wake.clear()
            await self._wake.wait()
        _, body = self._pending.popleft()
        return self.frame(body)


class Hub:
    def __init__(self) -> None:
        self.clients: set[HubClient] = set()

    def add(self, client_id: str, role: Role) -> HubClient:
        client = HubClient(client_id, role)
        self.clients.add(client)
        return client

    def remove(self, client: HubClient) -> None:
        client.closed = True
        self.clients.discard(client)

    def publish(self, message) -> None:
        """Queue `message` (a ServerMessage model) for every client. Call on the event loop."""
        if not self.clients:
            return
        kind, body = _body(message)
        for client in self.clients:
            client.offer(kind, body)

    def send_to(self, client: HubClient, message) -> None:
        kind, body = _body(message)
        client.offer(kind, body)
