"""`handover-console bridge --backend ros` end to end: Zenoh link -> bridge -> rospy adapter -> roscore ->
fake Fetch, with a real server stand-in; the robot holds on server loss and stops when the bridge dies."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import xmlrpc.client

import pytest

from policy.fact_schema import Otp
from policy.vocabulary import Control, Primitive
from robot_bridge.protocol import EventKind, HoldReason, RefusalReason
from tests.integration import ros_rig
from tests.integration.bridge_rig import (
    REPO,
    STARTUP_TIMEOUT_S,
    start_bridge_and_observer,
    start_server_stub,
    wait_until,
)
from tests.integration.ros_rig import FakeFetchProcess, use_master, write_test_config

pytestmark = [pytest.mark.integration, pytest.mark.slow]
ros_master = ros_rig.ros_master  # the module-scoped roscore fixture
HOLD_BUDGET_S = 0.5


@pytest.fixture
def ros_bridge(ros_master, tmp_path, monkeypatch):
    """(bridge process, observer, fake Fetch, master): a ROS bridge for robot fetch1 on a fresh fake Fetch."""
    use_master(monkeypatch, ros_master)
    config = write_test_config(tmp_path)
    fake = FakeFetchProcess(ros_master, config)
    try:
        bridge, observer = start_bridge_and_observer(
            "fetch1", "ros", "--ros-config", str(config), "--heartbeat-timeout", "0.48"
        )
    except BaseException:
        fake.stop()
        raise
    try:
        yield bridge, observer, fake, ros_master
    finally:
        observer.close()
        bridge.stop()
        fake.stop()


def _driving(observer):
    observer.states.wait_for(
        lambda s: s.primitive is Primitive.APPROACH and not s.held and s.base_linear != 0,
        STARTUP_TIMEOUT_S,
        "the Fetch driving toward the participant",
    )


def test_ros_bridge_holds_the_fetch_within_half_a_second_of_losing_the_server(ros_bridge):
    bridge, observer, fake, _ = ros_bridge
    info = observer.client.query_info(timeout=5.0)
    assert info is not None and info.backend == "ros"
    stub = start_server_stub(bridge)
    try:
        _driving(observer)
        killed_at = time.time()
        os.kill(stub.pid, signal.SIGKILL)
        event = observer.events.wait_for(
            lambda e: (
                e.kind is EventKind.HELD and e.hold_reason is HoldReason.SERVER_LOST and e.stamp >= killed_at
            ),
            3.0,
            "a HELD (SERVER_LOST) event",
        )
        assert event.stamp - killed_at < HOLD_BUDGET_S
        zero = wait_until(lambda: fake.zero_twist_since(killed_at), 2.0, "a zero Twist on the base topic")
        assert zero["t"] - killed_at < HOLD_BUDGET_S
        # held: the base stays where the zero Twist stopped it (states are throttled, so pick by stamp)
        first = observer.states.wait_for(lambda s: s.stamp > zero["t"] + 0.1, 3.0, "a state after the stop")
        later = observer.states.wait_for(lambda s: s.stamp > first.stamp + 0.3, 3.0, "a later state")
        assert later.held and abs(later.base_x - first.base_x) < 0.005
    finally:
        stub.kill()
        stub.wait()


def test_ros_bridge_estop_latches_until_reset(ros_bridge):
    _, observer, fake, _ = ros_bridge
    client = observer.client
    client.attach()
    assert client.send_and_wait(Primitive.APPROACH, otp=Otp.MIDDLE, timeout=5.0).accepted
    _driving(observer)
    stopped_at = time.time()
    assert client.send_and_wait(Control.ESTOP, timeout=2.0).accepted
    wait_until(lambda: fake.zero_twist_since(stopped_at), 1.0, "a zero Twist after ESTOP")
    observer.states.wait_for(lambda s: s.estopped and s.primitive is None, 2.0, "an e-stopped robot")
    refused = client.send_and_wait(Primitive.APPROACH, otp=Otp.MIDDLE, timeout=2.0)
    assert refused.reason is RefusalReason.ESTOP_LATCHED
    assert client.send_and_wait(Control.RESET, timeout=2.0).accepted
    # the robot stopped part-way: it is back in its phase before APPROACH, so APPROACH may start again
    assert client.send_and_wait(Primitive.APPROACH, otp=Otp.MIDDLE, timeout=2.0).accepted
    observer.events.wait_for(lambda e: e.kind is EventKind.DONE, 30.0, "APPROACH done after the reset")


def test_ros_bridge_killed_stops_the_fetch_and_leaves_no_node(ros_bridge):
    bridge, observer, fake, master = ros_bridge
    stub = start_server_stub(bridge)
    try:
        _driving(observer)
        killed_at = time.time()
        bridge.proc.kill()  # SIGKILL: no cleanup in the bridge; the adapter sees its stdin close
        zero = wait_until(lambda: fake.zero_twist_since(killed_at), 2.0, "the adapter's zero Twist")
        assert zero["t"] - killed_at < HOLD_BUDGET_S

        def adapter_gone() -> bool:
            code, _, _ = xmlrpc.client.ServerProxy(master.uri).lookupNode("/test", "/handover_bridge")
            return code != 1

        wait_until(adapter_gone, 10.0, "the adapter node to unregister", poll=0.1)
    finally:
        stub.kill()
        stub.wait()


def test_ros_bridge_without_a_ros_master_fails_in_one_line(tmp_path):
    from tests.integration.bridge_rig import endpoint, free_port

    config = (
        write_test_config(tmp_path, "")
        .read_text()
        .replace("startup_timeout_s = 20.0", "startup_timeout_s = 1.0")
    )
    (tmp_path / "ros.toml").write_text(config)
    uri = f"http://127.0.0.1:{free_port()}"  # nobody listens there
    env = {**os.environ, "ROS_MASTER_URI": uri, "ROS_HOME": str(tmp_path), "ROS_LOG_DIR": str(tmp_path)}
    run = subprocess.run(
        [sys.executable, "-m", "server.cli", "bridge", "--backend", "ros", "--robot", "fetch1"]
        + ["--listen", endpoint(free_port()), "--ros-config", str(tmp_path / "ros.toml")],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode != 0
    assert "Traceback" not in run.stderr + run.stdout
    assert (
        f"handover-console bridge: error: the ROS adapter did not start: no ROS master at {uri}" in run.stderr
    )


def test_ros_cameras_reach_the_zenoh_link_as_camera_frames(ros_bridge):
    """The fake Fetch's `sensor_msgs/CompressedImage` topics -> rospy adapter -> bridge -> `CameraFrame`s."""
    from robot_bridge.camera import jpeg_size
    from robot_bridge.protocol import CameraFrame, camera_key, cameras_key
    from tests.integration.bridge_rig import Collector

    _bridge, observer, _fake, _master = ros_bridge
    frames = Collector()
    subscriber = observer.session.declare_subscriber(
        cameras_key("fetch1"),
        lambda sample: frames((str(sample.key_expr), CameraFrame.from_bytes(sample.payload.to_bytes()))),
    )
    try:
        for camera in ("head", "room"):
            frames.wait_for(
                lambda f, c=camera: f[0] == camera_key("fetch1", c), STARTUP_TIMEOUT_S, f"a {camera} frame"
            )
        head = frames.wait_for(
            lambda f: f[0].endswith("/head") and f[1].seq >= 2, STARTUP_TIMEOUT_S, "a third head frame"
        )[1]
        assert jpeg_size(head.data) == (head.width, head.height) == (320, 240)
        assert abs(time.time() - head.stamp) < 10.0  # the ROS header stamp, the fake Fetch's wall clock
        seqs = [f.seq for key, f in frames.snapshot() if key.endswith("/head")]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    finally:
        subscriber.undeclare()
