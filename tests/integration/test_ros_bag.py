"""ROS bag import: a bag recorded with `rosbag record` from the fake Fetch while the ROS backend runs an
episode (and starts the next), imported with `handover-console import SESSION.bag`."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import xmlrpc.client

import numpy as np
import pytest

from policy.fact_schema import Otp, Status
from policy.vocabulary import Primitive
from robot_bridge.lab import OTP_GOALS
from robot_bridge.ros.backend import RosBackend
from robot_bridge.ros.bag_import import BagImportError, bag_to_fact_session
from robot_bridge.ros.config import load_ros_config
from tests.integration.bridge_rig import REPO, wait_until
from tests.integration.ros_rig import FakeFetchProcess, RosMaster, wait_idle, wait_observed, write_test_config

pytestmark = [pytest.mark.integration, pytest.mark.slow]
TOPICS = ["/tf", "/tf_static", "/joint_states", "/body_pose", "/base_controller/command"]
TOPICS.append("/arm_controller/joint_velocity/command")
EPISODE = [(Primitive.APPROACH, Otp.LEFT), (Primitive.REACH, None), (Primitive.RETRACT, None)]
EPISODE += [(Primitive.STORAGE_EXCHANGE, None), (Primitive.APPROACH, Otp.RIGHT)]


def _recording(master: RosMaster) -> bool:
    _, _, (_, subscribers, _) = xmlrpc.client.ServerProxy(master.uri).getSystemState("/test")
    subscribed = {topic for topic, nodes in subscribers if any(n.startswith("/record") for n in nodes)}
    return set(TOPICS) - {"/tf_static"} <= subscribed


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """(bag path, config path): one episode and the start of the next, recorded from the fake Fetch."""
    tmp = tmp_path_factory.mktemp("bag")
    master = RosMaster(tmp / "ros_home")
    config = write_test_config(tmp)
    bag = tmp / "p7_2026-12-17.bag"
    fake = recorder = backend = None
    with pytest.MonkeyPatch.context() as env:
        for name in ("ROS_MASTER_URI", "ROS_HOME", "ROS_LOG_DIR", "ROS_HOSTNAME"):
            env.setenv(name, master.env[name])
        try:
            fake = FakeFetchProcess(master, config)
            recorder = subprocess.Popen(
                ["rosbag", "record", "-O", str(bag), *TOPICS],
                env=master.env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
            wait_until(lambda: _recording(master), 30.0, "rosbag record subscribing", poll=0.1)
            backend = RosBackend.create(load_ros_config(config))
            wait_observed(backend)
            for primitive, otp in EPISODE:
                backend.execute(primitive, otp)
                wait_idle(backend, 30.0, primitive.value)
        finally:
            if backend is not None:
                backend.close()
            if recorder is not None:
                os.killpg(recorder.pid, signal.SIGINT)  # rosbag closes the bag cleanly on SIGINT
                recorder.wait(timeout=20)
            if fake is not None:
                fake.stop()
            master.stop()
    wait_until(bag.exists, 10.0, "the closed bag")
    yield bag, config


def test_ros_bag_becomes_the_fact_session_of_the_episode(recorded):
    bag, config_path = recorded
    config = load_ros_config(config_path)
    session = bag_to_fact_session(bag, config)
    status = [session.category("status", i) for i in range(len(session))]
    phases = [s for i, s in enumerate(status) if i == 0 or s is not status[i - 1]]
    assert phases == [
        Status.ROTATE_TO_PARTICIPANT,
        Status.TO_PARTICIPANT,
        Status.PARTICIPANT_HANDOVER,
        Status.ROTATE_TO_OPERATOR,
        Status.TO_OPERATOR,
        Status.OPERATOR_HANDOVER,
        Status.ROTATE_TO_PARTICIPANT,
        Status.TO_PARTICIPANT,
    ]
    second = max(i for i, s in enumerate(status) if s is Status.TO_PARTICIPANT and status[i - 1] is not s)
    assert set(session.episode[:second]) == {0} and set(session.episode[second:]) == {1}
    assert np.array_equal(session.time, [0.1 * i for i in range(len(session))])

    first = session.episode == 0
    otp = {session.category("handover status", i) for i in np.flatnonzero(first)}
    assert otp == {Otp.LEFT}  # the reach went to the left goal
    assert np.allclose(session.values("handover_goal (y)")[first], OTP_GOALS[Otp.LEFT][0][1])
    assert session.values("gripper (y)")[first].max() == pytest.approx(OTP_GOALS[Otp.LEFT][0][1], abs=0.03)
    at_participant = status.index(Status.PARTICIPANT_HANDOVER)
    assert session.values("base (x)")[at_participant] == pytest.approx(config.participant_x, abs=0.05)
    assert session.values("base (x)")[second - 1] == pytest.approx(config.storage_x, abs=0.05)
    assert session.values("base (linear)")[first].max() > 0.5  # the drive commands, normalised

    seen = np.flatnonzero(session.pose.any(axis=1))
    assert len(seen) > 0.9 * len(session) and np.isfinite(session.pose).all()
    assert session.pose[seen, 3::4].max() > 0.5  # visibility of the simulated participant's keypoints


def test_ros_bag_imports_with_the_cli_once(recorded, tmp_path):
    bag, _ = recorded
    db = tmp_path / "study.db"

    def run():
        cmd = [sys.executable, "-m", "server.cli", "import", str(bag), "--db", str(db)]
        return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)

    first = run()
    assert first.returncode == 0, first.stdout + first.stderr
    assert f"imported {bag} as session 1 (" in first.stdout
    again = run()  # the same bag gives the same FACT bytes: refused as a duplicate
    assert again.returncode != 0 and "Traceback" not in again.stdout + again.stderr
    assert "not imported" in again.stdout


def test_ros_bag_that_is_not_a_bag_is_refused_in_one_line(tmp_path):
    fake = tmp_path / "p9_broken.bag"
    fake.write_text("not a bag\n")
    with pytest.raises(BagImportError, match="not a readable ROS bag") as info:
        bag_to_fact_session(fake)
    assert "\n" not in str(info.value)
    with pytest.raises(BagImportError, match="no such file"):
        bag_to_fact_session(tmp_path / "missing.bag")


# A lab whose robot publishes under other names: what `import --ros-config` is for.
RENAMED = """\
[ros]
map_frame = "odom"
base_frame = "base"
gripper_frame = "hand"
joint_states_topic = "/fetch/joint_states"
body_pose_topic = "/person/body_pose"
storage_x = -0.55
"""


def test_ros_bag_with_its_own_topics_and_frames_imports_with_ros_config(tmp_path):
    master = RosMaster(tmp_path / "ros_home")
    config = tmp_path / "lab.toml"
    config.write_text(RENAMED)
    bag = tmp_path / "p8_2026-12-17.bag"
    try:
        fake = FakeFetchProcess(master, config)  # the fake Fetch publishes under the config's names
        try:
            topics = ["/tf", "/tf_static", "/fetch/joint_states", "/person/body_pose"]
            record = subprocess.run(
                ["rosbag", "record", "--duration=3", "-O", str(bag), *topics],
                env=master.env,
                capture_output=True,
                text=True,
                timeout=60,
            )
        finally:
            fake.stop()
    finally:
        master.stop()
    assert record.returncode == 0 and bag.exists(), record.stdout + record.stderr

    def run(db, *extra):
        cmd = [sys.executable, "-m", "server.cli", "import", str(bag), "--db", str(db), *extra]
        return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)

    plain = run(tmp_path / "plain.db")  # the Fetch defaults: nothing of this robot is in the bag
    assert plain.returncode != 0 and "Traceback" not in plain.stdout + plain.stderr
    assert "no tf map->base_link with /joint_states in the bag" in plain.stdout
    db = tmp_path / "study.db"
    done = run(db, "--ros-config", str(config))
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"imported {bag} as session 1 (" in done.stdout
    with sqlite3.connect(db) as con:
        rows = con.execute("SELECT base_x, gripper_z, pose FROM frames ORDER BY step").fetchall()
    assert len(rows) >= 10  # 0.1 s steps of the ~3 s recorded
    assert all(x == pytest.approx(-0.55, abs=1e-6) for x, _, _ in rows)  # tf odom -> base: the config's desk
    assert all(z > 0 for _, z, _ in rows)  # tf base -> hand
    assert np.frombuffer(rows[-1][2], "<f8")[3::4].max() > 0.5  # /person/body_pose

    bad = tmp_path / "bad.toml"
    bad.write_text('[ros]\nmap_frames = "odom"\n')
    refused = run(tmp_path / "never.db", "--ros-config", str(bad))
    lines = (refused.stdout + refused.stderr).strip().splitlines()
    assert refused.returncode != 0 and len(lines) == 1 and "unknown setting 'map_frames'" in lines[0], lines
    assert not (tmp_path / "never.db").exists()
