"""examples/robot_link_client.py runs against a real sim bridge and shows the loop working."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.integration.bridge_rig import REPO, BridgeProcess, endpoint, free_port

pytestmark = pytest.mark.integration


@pytest.mark.slow
def test_the_client_example_drives_a_simulated_robot():
    bridge = BridgeProcess("fetch1", "sim")
    try:
        result = subprocess.run(
            [
                sys.executable,
                "examples/robot_link_client.py",
                "--connect",
                bridge.endpoint,
                "--listen",
                endpoint(free_port()),
                "--robot",
                "fetch1",
            ],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        bridge.stop()
    out = result.stdout
    assert result.returncode == 0, out + result.stderr
    assert "sim backend, protocol v1" in out
    assert "ack    APPROACH  accepted=True" in out and "ack    RESUME    accepted=True" in out
    assert "event  HELD" in out and "event  DONE      APPROACH" in out
