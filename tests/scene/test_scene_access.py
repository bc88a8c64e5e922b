"""The 3D view's gate: the scene key and the view's own Origins (a real viser server and real clients)."""

from __future__ import annotations

import asyncio

import pytest
import viser
import websockets

from server.scene import LabScene
from server.scene_access import CLOSE_BAD_KEY, CLOSE_BAD_ORIGIN, SceneGate, scene_origins


@pytest.fixture(scope="module")
def scene():
    lab = LabScene(port=0, allowed_origins=["http://lab-pc.local:8000"])
    yield lab
    lab.close()


async def first_messages(url: str, origin: str | None) -> tuple[int, int | None]:
    """(messages received within 1 s, close code or None if the connection stayed open)."""
    count = 0
    try:
        async with websockets.connect(
            url, subprotocols=[f"viser-v{viser.__version__}"], origin=origin, open_timeout=10, max_size=None
        ) as ws:
            while True:
                await asyncio.wait_for(ws.recv(), 1.0)
                count += 1
    except TimeoutError:
        return count, None
    except websockets.ConnectionClosed as exc:
        return count, exc.rcvd.code if exc.rcvd else None


def test_scene_origins_are_the_views_own_hosts_and_the_consoles_allowed_hosts_on_the_scene_port():
    assert scene_origins("127.0.0.1", 8081) == {"http://127.0.0.1:8081", "http://localhost:8081"}
    assert scene_origins("0.0.0.0", 8081, ["https://lab-pc:8000", "not a url"]) == {
        "http://0.0.0.0:8081",
        "https://lab-pc:8081",
    }


def test_refusal_rule():
    gate = SceneGate({"http://localhost:1"}, key="k1")
    assert gate.refusal("/?key=k1", "http://localhost:1") is None
    assert gate.refusal("/?key=k1", None) is None  # a script, not a browser
    assert gate.refusal("/?key=k2", None)[0] == CLOSE_BAD_KEY
    assert gate.refusal("/", "http://localhost:1")[0] == CLOSE_BAD_KEY
    assert gate.refusal("/?key=k1", "http://evil.example")[0] == CLOSE_BAD_ORIGIN


def test_the_view_streams_only_with_its_key_and_from_its_own_origin(scene):
    base = f"ws://127.0.0.1:{scene.port}/"
    own = f"http://localhost:{scene.port}"
    assert asyncio.run(first_messages(base, own)) == (0, CLOSE_BAD_KEY)
    keyed = f"{base}?key={scene.gate.key}"
    assert asyncio.run(first_messages(keyed, "http://evil.example")) == (0, CLOSE_BAD_ORIGIN)
    assert asyncio.run(first_messages(keyed, f"http://lab-pc.local:{scene.port}"))[0] > 0
    received, closed = asyncio.run(first_messages(keyed, own))
    assert received > 0 and closed is None


def test_url_carries_the_key_and_a_new_scene_gets_a_new_key(scene):
    assert scene.url == f"http://127.0.0.1:{scene.port}/?key={scene.gate.key}"
    assert SceneGate(set()).key != scene.gate.key and len(scene.gate.key) >= 32
