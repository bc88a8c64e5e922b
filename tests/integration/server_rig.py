"""A real server subprocess (`handover-console serve`), sim bridge subprocesses, and a WebSocket collector.

The server listens for Zenoh on a free loopback port; each bridge connects to it.
Tokens are fixed in the TOML settings so tests can log in. Waits use deadlines.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx

from server.serve import stop_process
from tests.integration.bridge_rig import REPO, STARTUP_TIMEOUT_S, Collector, free_port, wait_until

TOKENS = {"operator": "op-secret-token", "observer": "obs-secret-token", "viewer": "view-secret-token"}


class ServerProcess:
    def __init__(self, tmp: Path, **settings):
        self.zenoh_port = free_port()
        self.db = tmp / "study.db"
        values = dict(
            database=str(self.db),
            port=0,
            zenoh_listen=[f"tcp/127.0.0.1:{self.zenoh_port}"],
            operator_token=TOKENS["operator"],
            observer_token=TOKENS["observer"],
            viewer_token=TOKENS["viewer"],
            policy="constant",
            scene_enabled=False,
            grace_period_s=0.3,
            proposal_expiry_s=1.5,
            reject_cooldown_s=0.0,
            log_level="WARNING",
        )
        values.update(settings)
        config = tmp / "server.toml"
        config.write_text("".join(f"{k} = {json.dumps(v)}\n" for k, v in values.items()))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "server.cli", "serve", "--config", str(config)],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        found = wait_until(
            lambda: self.proc.poll() is not None or self._port(), STARTUP_TIMEOUT_S, "the server's URL"
        )
        if self.proc.poll() is not None:
            raise AssertionError("server exited:\n" + "\n".join(self.lines))
        self.port = found
        self.base = f"http://127.0.0.1:{self.port}"
        self.http = httpx.Client(base_url=self.base, timeout=10)

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.decode(errors="replace").rstrip())

    def _port(self) -> int | None:
        for line in self.lines:
            m = re.search(r"serving on http://127\.0\.0\.1:(\d+)", line)
            if m:
                return int(m.group(1))
        return None

    @property
    def zenoh_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.zenoh_port}"

    def headers(self, role: str = "operator", client: str = "tab1") -> dict:
        return {"Authorization": f"Bearer {TOKENS[role]}", "X-Client-Id": client}

    def get(self, path: str, role: str = "operator", client: str = "tab1"):
        return self.http.get(path, headers=self.headers(role, client))

    def post(self, path: str, body: dict | None = None, role: str = "operator", client: str = "tab1"):
        return self.http.post(path, json=body or {}, headers=self.headers(role, client))

    def put(self, path: str, body: dict, role: str = "operator", client: str = "tab1"):
        return self.http.put(path, json=body, headers=self.headers(role, client))

    def robot(self, robot_id: str) -> dict:
        return self.get(f"/api/robots/{robot_id}").json()

    def wait_robot(self, robot_id: str, timeout: float = STARTUP_TIMEOUT_S) -> dict:
        def alive():
            robots = self.http.get("/api/health").json()["robots"]
            return next((r for r in robots if r["robot_id"] == robot_id and r["alive"]), None)

        return wait_until(alive, timeout, f"robot {robot_id} alive on the server", poll=0.05)

    def stop(self) -> None:
        self.http.close()
        stop_process(self.proc, timeout=10)


class SimBridge:
    """`handover-console bridge --backend sim` connecting to the server's Zenoh endpoint."""

    def __init__(self, robot_id: str, server_endpoint: str, speed: float = 10.0, *extra: str):
        self.robot_id = robot_id
        cmd = [
            sys.executable,
            "-m",
            "server.cli",
            "bridge",
            "--backend",
            "sim",
            "--robot",
            robot_id,
            "--connect",
            server_endpoint,
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
            "--speed",
            str(speed),
            "--log-level",
            "WARNING",
            *extra,
        ]
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def stop(self) -> None:
        stop_process(self.proc)


class WsClient:
    """A browser-like WebSocket client collecting every server message in a thread."""

    def __init__(
        self, server: ServerProcess, role: str = "operator", client: str = "tab1", origin: str | None = None
    ):
        from websockets.sync.client import connect

        url = f"ws://127.0.0.1:{server.port}/ws?token={TOKENS[role]}&client_id={client}"
        self.ws = connect(url, origin=origin or server.base, open_timeout=10)
        self.messages = Collector()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for text in self.ws:
                message = json.loads(text)
                message["_received"] = time.time()
                self.messages(message)
        except Exception:
            pass

    def wait(self, predicate, timeout: float = 10.0, what: str = "a WebSocket message") -> dict:
        return self.messages.wait_for(predicate, timeout, what)

    def send(self, message: dict) -> None:
        self.ws.send(json.dumps(message))

    def close(self) -> None:
        self.ws.close()


def is_proposal(
    robot_id: str, point: str | None = None, status: str = "pending", session_id: int | None = None
):
    """Matches proposal messages; with `session_id` only those of that session (not of the automatic one before)."""

    def check(m: dict) -> bool:
        p = m.get("proposal") if m["type"] == "proposal" else None
        return (
            bool(p)
            and p["robot_id"] == robot_id
            and p["status"] == status
            and (point is None or p["decision_point"] == point)
            and (session_id is None or p["session_id"] == session_id)
        )

    return check


def robot_state(robot_id: str, predicate):
    return lambda m: m["type"] == "robot_state" and m["robot_id"] == robot_id and predicate(m["state"])
