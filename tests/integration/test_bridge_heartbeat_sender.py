"""A heartbeat counts only from a sender that holds a live controller token: a rogue peer's heartbeats do not
keep a robot moving once its real server hangs (real bridge and server-stub processes, Zenoh on loopback)."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from robot_bridge.protocol import PROTOCOL_VERSION, Heartbeat, HoldReason, heartbeat_key
from tests.integration.test_bridge_safety import HOLD_BUDGET_S, _held_event, moving_sim_robot  # noqa: F401

pytestmark = pytest.mark.integration


def test_a_rogues_heartbeats_do_not_keep_a_robot_moving_after_its_server_hangs(moving_sim_robot):  # noqa: F811
    observer, stub = moving_sim_robot
    stop = threading.Event()
    publisher = observer.session.declare_publisher(heartbeat_key("fetch1"), express=True)

    def rogue_beats() -> None:  # faster than the server's own, with no controller token of its own
        seq = 0
        while not stop.wait(0.05):
            seq += 1
            beat = Heartbeat(
                sender="rogue-1", seq=seq, sent_at=time.time(), protocol_version=PROTOCOL_VERSION
            )
            publisher.put(beat.to_bytes())

    rogue = threading.Thread(target=rogue_beats, daemon=True)
    rogue.start()
    try:
        stopped_at = time.time()
        os.kill(stub.pid, signal.SIGSTOP)  # the server hangs: its token stays, its heartbeats stop
        try:
            event = _held_event(observer, HoldReason.HEARTBEAT_STALE, after=stopped_at)
        finally:
            os.kill(stub.pid, signal.SIGKILL)
        assert event.stamp - stopped_at < HOLD_BUDGET_S, (
            f"held {event.stamp - stopped_at:.3f} s after the stop"
        )
    finally:
        stop.set()
        rogue.join(2)
    info = observer.client.query_info(timeout=2.0)
    assert info is not None and info.counters.heartbeats_ignored > 0
