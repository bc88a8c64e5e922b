"""The live loop drives the viser scene when it is enabled, and the console learns its URL."""

from __future__ import annotations

import httpx
import pytest

from tests.integration.bridge_rig import wait_until
from tests.server.api_rig import InProcessServer
from tests.server.live_fakes import AT_PARTICIPANT, pose, state


@pytest.fixture
def server(tmp_path):
    server = InProcessServer(tmp_path, scene_enabled=True)
    yield server
    server.stop()


def test_scene_url_in_config_and_robot_updates_reach_the_scene(server):
    with httpx.Client(base_url=server.base, headers=server.headers("viewer")) as http:
        url = http.get("/api/config").json()["scene_url"]
        assert url == f"http://127.0.0.1:{server.runtime.scene.port}/?key={server.runtime.scene.gate.key}"
        assert "<html" in httpx.get(url).text.lower()
    scene = server.runtime.scene
    assert server.live.scene is scene
    before = scene.node_count()
    for i in range(1, 40):
        server.call_sync(
            lambda i=i: (
                server.live.on_state(state(i, t=0.1 * i, **AT_PARTICIPANT)),
                server.live.on_pose(pose(i, 0.1 * i)),
            )
        )
    wait_until(lambda: "PARTICIPANT" in scene._status.text.upper(), 5, "the robot's status in the 3D view")
    assert scene.node_count() == before  # updates move nodes, never add them
