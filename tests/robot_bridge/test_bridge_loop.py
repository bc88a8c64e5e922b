"""The bridge's loop in-process on a real (loopback) Zenoh session: a failing backend never stops it."""

from __future__ import annotations

import logging
import socket
import threading

from robot_bridge.backend import FakeBackend
from robot_bridge.bridge import Bridge, BridgeConfig
from robot_bridge.link import LinkConfig


class BrokenStepBackend(FakeBackend):
    def step(self, dt: float) -> None:
        raise RuntimeError("encoder read failed")


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def test_a_backend_that_fails_every_step_is_logged_rarely_and_the_loop_keeps_publishing(caplog):
    backend = BrokenStepBackend()
    bridge = Bridge(
        BridgeConfig(robot_id="r1", link=LinkConfig(listen=(_free_endpoint(),)), rate_hz=50), backend
    )
    bridge.start()
    try:
        with caplog.at_level(logging.ERROR, logger="robot_bridge.bridge"):
            bridge.run(threading.Event(), max_seconds=1.0)
    finally:
        bridge.close()
    failures = [r for r in caplog.records if "bridge loop step failed" in r.getMessage()]
    assert len(failures) == 1  # 50 failures a second, one log line
    assert bridge.runtime.counters().pose_frames >= 30  # and state and frames kept flowing
