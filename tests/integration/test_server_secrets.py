"""The web surface of a real `handover-console serve` process with a sim robot and the 3D view.

Through a whole session (login URL, REST calls, the live WebSocket, the 3D view's WebSocket with and
without its key) no role token or scene key appears in any line the server writes, except the login
URLs and the 3D view URL it prints once at start-up; the study database and its -wal/-shm are 0600;
every page carries the security headers; /docs works with no outside URL; the 3D view refuses a
WebSocket without its key or from a foreign Origin before sending a single message.
"""

from __future__ import annotations

import asyncio
import re
import stat

import httpx
import pytest
import viser
import websockets
from websockets.sync.client import connect

from tests.integration.bridge_rig import wait_until
from tests.integration.server_rig import TOKENS, ServerProcess, SimBridge, WsClient

pytestmark = [pytest.mark.integration, pytest.mark.slow]
ROBOT = "s-secrets"
BANNER = re.compile(r"^\s+(operator|observer|viewer|3D view):\s+http://")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = ServerProcess(tmp_path_factory.mktemp("secrets"), scene_enabled=True, log_level="DEBUG")
    bridge = SimBridge(ROBOT, server.zenoh_endpoint, 4.0)
    try:
        server.wait_robot(ROBOT)
        yield server
    finally:
        bridge.stop()
        server.stop()


def scene_url(server: ServerProcess) -> str:
    return server.get("/api/config").json()["scene_url"]


async def scene_messages(url: str, origin: str | None, seconds: float = 1.5) -> tuple[int, int | None]:
    """(messages received, close code or None if still open) for a viser client on `url`."""
    count = 0
    try:
        async with websockets.connect(
            url, subprotocols=[f"viser-v{viser.__version__}"], origin=origin, max_size=None, open_timeout=10
        ) as ws:
            loop = asyncio.get_running_loop()
            end = loop.time() + seconds
            while loop.time() < end:
                try:
                    await asyncio.wait_for(ws.recv(), max(0.05, end - loop.time()))
                    count += 1
                except TimeoutError:
                    pass
    except websockets.ConnectionClosed as exc:
        return count, exc.rcvd.code if exc.rcvd else None
    return count, None


def test_scene_websocket_needs_its_key_and_its_own_origin(server):
    url = scene_url(server)
    port = int(re.search(r":(\d+)/", url).group(1))
    key = re.search(r"key=([^&]+)", url).group(1)
    own = f"http://localhost:{port}"
    assert asyncio.run(scene_messages(f"ws://127.0.0.1:{port}/", own)) == (0, 4401)
    assert asyncio.run(scene_messages(f"ws://127.0.0.1:{port}/?key=wrong", own)) == (0, 4401)
    assert asyncio.run(scene_messages(f"ws://127.0.0.1:{port}/?key={key}", "http://evil.example")) == (
        0,
        4403,
    )
    received, closed = asyncio.run(scene_messages(f"ws://127.0.0.1:{port}/?key={key}", own))
    assert received > 0 and closed is None


def test_pages_carry_security_headers_and_docs_work_offline(server):
    for path in ("/", "/observer.html", "/docs", "/api/health", "/openapi.json"):
        r = server.http.get(path)
        assert r.status_code == 200, path
        csp = r.headers["content-security-policy"]
        assert "frame-ancestors 'none'" in csp and "script-src 'self'" in csp, path
        assert (
            r.headers["referrer-policy"] == "no-referrer" and r.headers["x-content-type-options"] == "nosniff"
        )
    docs = server.http.get("/docs").text
    assert "http" not in docs.replace("http-equiv", "")  # every asset is ours, by relative URL
    for asset in re.findall(r'(?:src|href)="([^"]+)"', docs):
        assert server.http.get(asset).status_code == 200, asset
    assert server.http.get("/redoc").status_code == 404


def test_database_and_its_side_files_are_private(server):
    for suffix in ("", "-wal", "-shm"):
        path = server.db.with_name(server.db.name + suffix)
        assert path.exists(), path
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path


def test_no_secret_in_any_log_line_through_a_session(server):
    # A whole session's worth of secret-carrying requests: the login URL, REST with bearer tokens,
    # the live WebSocket (token in its URL), a refused one, and the 3D view's key.
    login = httpx.get(f"{server.base}/?token={TOKENS['operator']}")
    assert login.status_code == 200
    ws = WsClient(server, "operator", "secrets-tab")
    ws.wait(lambda m: m["type"] == "snapshot", 15, "the snapshot")
    assert server.post(f"/api/robots/{ROBOT}/lease", {}).status_code in (200, 409)
    assert server.get("/api/sessions").status_code == 200
    assert server.get(f"/api/robots/{ROBOT}", role="viewer").status_code == 200
    assert server.post("/api/sessions", {}, role="viewer").status_code == 403
    assert server.http.get("/api/me", headers={"Authorization": "Bearer wrong-token"}).status_code == 401
    with connect(f"ws://127.0.0.1:{server.port}/ws?token=not-{TOKENS['observer']}", open_timeout=10) as bad:
        with pytest.raises(websockets.ConnectionClosed):
            bad.recv(timeout=10)
    url = scene_url(server)
    key = re.search(r"key=([^&]+)", url).group(1)
    asyncio.run(scene_messages(url.replace("http://", "ws://"), None, 0.5))
    asyncio.run(scene_messages(url.replace("http://", "ws://").replace(key, "x" + key), None, 0.5))
    ws.close()
    # uvicorn logs the WebSocket lines at INFO; wait until ours is there, redacted.
    wait_until(
        lambda: any("/ws?token=[redacted]" in line for line in server.lines), 10, "the WebSocket log line"
    )

    secrets = [*TOKENS.values(), key]
    banner = [line for line in server.lines if BANNER.match(line)]
    assert len(banner) == 4  # three login URLs and the 3D view, printed once
    leaks = [line for line in server.lines if not BANNER.match(line) and any(s in line for s in secrets)]
    assert not leaks, "\n".join(leaks)
