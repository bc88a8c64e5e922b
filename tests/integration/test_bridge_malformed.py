"""10,000 malformed payloads on the robot's input keys: counted, logged, and the bridge keeps working."""

from __future__ import annotations

import json

import pytest
import zenoh

from policy.vocabulary import Control
from robot_bridge.protocol import command_key, heartbeat_key
from tests.integration.bridge_rig import start_bridge_and_observer, wait_until, write_fact_file

pytestmark = pytest.mark.integration

GARBAGE = [
    b"",
    b"\x00\xff\xfe garbage",
    b"{not json",
    b'{"type": "primitive"}',
    b'{"type": "teleport", "x": 1}',
    json.dumps(
        {
            "type": "control",
            "command_id": "x",
            "sender": "s",
            "seq": -1,
            "issued_at": 0,
            "expires_at": 0,
            "control": "HOLD",
        }
    ).encode(),
    json.dumps({"type": "robot_state", "robot_id": "fetch1"}).encode(),
    b"[" * 5000,  # deeply nested
    b"x" * 100_000,  # oversized
    b'{"type": "heartbeat", "sender": "s", "seq": 1, "sent_at": 0, "protocol_version": 1, "extra": 1}',
    # strict types: a string for an int, a non-finite float
    b'{"type": "control", "command_id": "x", "sender": "s", "seq": "5", "issued_at": 0, "expires_at": 0,'
    b' "control": "HOLD"}',
    b'{"type": "heartbeat", "sender": "s", "seq": 1, "sent_at": Infinity, "protocol_version": 1}',
]


def test_ten_thousand_malformed_payloads_leave_the_bridge_running_and_counted(tmp_path):
    bridge, observer = start_bridge_and_observer(
        "fetch1", "replay", "--file", str(write_fact_file(tmp_path / "p2.csv"))
    )
    try:
        robot = observer.client.robot_id
        cmd_pub = observer.session.declare_publisher(
            command_key(robot), congestion_control=zenoh.CongestionControl.BLOCK
        )
        hb_pub = observer.session.declare_publisher(
            heartbeat_key(robot), congestion_control=zenoh.CongestionControl.BLOCK
        )
        total = 10_000
        for i in range(total):
            (cmd_pub if i % 2 == 0 else hb_pub).put(GARBAGE[i % len(GARBAGE)])

        def counted():
            info = observer.client.query_info(timeout=1.0)
            return info if info is not None and info.counters.malformed >= total else None

        info = wait_until(counted, 30.0, f"{total} malformed payloads counted", poll=0.2)
        assert info.counters.malformed == total
        assert info.counters.accepted == 0 and info.counters.refused == 0
        assert bridge.proc.poll() is None, "the bridge died"
        # still serving: a valid command is acknowledged and frames keep coming
        ack = observer.client.send_and_wait(Control.HOLD, timeout=2.0)
        assert ack is not None and ack.accepted
        frames_before = len(observer.poses.snapshot())
        wait_until(lambda: len(observer.poses.snapshot()) > frames_before + 5, 3.0, "more pose frames")
    finally:
        observer.close()
        bridge.stop()
    log = bridge.output()
    # rate-limited per (key, reason), each with its reason: a few lines, not 10,000
    assert 1 <= log.count("malformed payload") <= 40, log[-2000:]
    assert "on cmd" in log and "control.seq: Input should be a valid integer" in log
    assert "on heartbeat" in log and "heartbeat.sent_at: Input should be a finite number" in log
