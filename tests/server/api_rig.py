"""An in-process server (uvicorn in a thread, real HTTP on a free port) with fixed tokens and a fake robot."""

from __future__ import annotations

import asyncio
import socket
import threading
import time

import uvicorn

from server.app import create_app
from server.server_runtime import ServerRuntime
from server.settings import Settings
from tests.server.live_fakes import FakeLink

TOKENS = {"operator": "op-token-123", "observer": "obs-token-123", "viewer": "view-token-123"}


class InProcessServer:
    def __init__(self, tmp_path, **overrides):
        values = dict(
            database=tmp_path / "api.db",
            zenoh_enabled=False,
            scene_enabled=False,
            policy="constant",
            operator_token=TOKENS["operator"],
            observer_token=TOKENS["observer"],
            viewer_token=TOKENS["viewer"],
            log_level="WARNING",
            telemetry_flush_s=0.05,
        )
        values.update(overrides)
        self.settings = Settings(**values)
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.runtime = ServerRuntime(self.settings)
        self.runtime.port = self.sock.getsockname()[1]
        self.app = create_app(self.settings, runtime=self.runtime)
        self.server = uvicorn.Server(uvicorn.Config(self.app, log_level="warning", lifespan="on"))
        self.thread = threading.Thread(target=lambda: self.server.run(sockets=[self.sock]), daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            if time.monotonic() > deadline:
                raise AssertionError("in-process server did not start")
            time.sleep(0.01)
        self.base = f"http://127.0.0.1:{self.runtime.port}"
        self.link = FakeLink()
        self.live = self.call(self.runtime.add_robot("r1", self.link))
        self.link.live = self.live
        self.call_sync(lambda: self.live.on_alive(True))

    def call(self, coro):
        return asyncio.run_coroutine_threadsafe(coro, self.runtime.loop).result(10)

    def call_sync(self, fn):
        async def wrapper():
            return fn()

        return self.call(wrapper())

    def headers(self, role: str | None = "operator", client: str = "tab1") -> dict:
        if role is None:
            return {"X-Client-Id": client}
        token = TOKENS.get(role) or self.runtime.tokens.new_tokens[role]  # participant: generated at start
        return {"X-Client-Id": client, "Authorization": f"Bearer {token}"}

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(10)
