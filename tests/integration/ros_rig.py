"""Helpers for the ROS backend tests: a real roscore on a free port, the fake Fetch node, a test config.

Everything is real: `roscore -p PORT` with a scratch ROS_HOME, rospy nodes as `/usr/bin/python3`
subprocesses in their own process groups (killed as groups), waits on deadlines. A missing ROS install
fails the test (scripts/install-ros.sh installs it), it never skips.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest

from robot_bridge.ros.launch import FakeFetchNode, RosCore
from tests.integration.bridge_rig import free_port, wait_until

ROS_PYTHON = "/usr/bin/python3"
ROS_STARTUP_TIMEOUT_S = 30.0  # roscore + a rospy node on a busy 2-core machine
# Faster than a Fetch so that a whole episode runs in a few seconds; everything else is the defaults.
TEST_CONFIG = """\
[ros]
max_linear = 1.0
max_angular = 2.0
max_joint_speed = 2.0
gain = 6.0
exchange_s = 0.3
startup_timeout_s = 20.0
"""


class RosMaster(RosCore):
    """`roscore -p PORT` on a free port (robot_bridge/ros/launch.py); `env` holds ROS_MASTER_URI and ROS_HOME
    for the processes that use it."""

    def __init__(self, home: Path):
        super().__init__(home, free_port(), timeout=ROS_STARTUP_TIMEOUT_S)


class FakeFetchProcess(FakeFetchNode):
    """The fake Fetch on `master` recording what it receives; `commands()` reads that record."""

    def __init__(self, master: RosMaster, config: Path, *extra: str):
        self.record = config.parent / f"fake-fetch-{free_port()}.jsonl"
        log = config.parent / f"{self.record.stem}.log"
        super().__init__(
            master.env,
            log,
            config,
            ["--record", str(self.record), *extra],
            ros_python=ROS_PYTHON,
            timeout=ROS_STARTUP_TIMEOUT_S,
        )

    def commands(self, what: str | None = None, since: float = 0.0) -> list[dict]:
        if not self.record.exists():
            return []
        rows = [json.loads(line) for line in self.record.read_text().splitlines() if line.endswith("}")]
        return [r for r in rows if r["t"] >= since and (what is None or r["what"] == what)]

    def zero_twist_since(self, since: float) -> dict | None:
        return next((r for r in self.commands("twist", since) if r["values"] == [0.0, 0.0]), None)


# A rospy probe: the transform map -> base_link as ROS itself has it (odometry), printed as JSON [x, y, yaw].
_BASE_POSE = """
import json, math, sys, rospy, tf2_ros
rospy.init_node("handover_test_probe", anonymous=True, disable_signals=True)
buffer = tf2_ros.Buffer()
listener = tf2_ros.TransformListener(buffer)
t = buffer.lookup_transform(sys.argv[1], sys.argv[2], rospy.Time(0), rospy.Duration(20.0)).transform
print(json.dumps([t.translation.x, t.translation.y, 2 * math.atan2(t.rotation.z, t.rotation.w)]), flush=True)
"""


def ros_base_pose(env: dict, map_frame: str = "map", base_frame: str = "base_link") -> tuple[float, ...]:
    """(x, y, yaw) of the base on the master of `env`, read by a rospy node of its own from tf."""
    done = subprocess.run(
        [ROS_PYTHON, "-c", _BASE_POSE, map_frame, base_frame],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, f"the tf probe failed: {done.stderr[-2000:]}"
    return tuple(json.loads(done.stdout.strip().splitlines()[-1]))


def write_test_config(directory: Path, extra: str = "") -> Path:
    path = directory / "ros.toml"
    path.write_text(TEST_CONFIG + extra)
    return path


def wait_observed(backend, timeout: float = 20.0) -> None:
    """Until tf and joint states from the (fake) robot have come through the adapter."""
    wait_until(
        lambda: backend.channel.robot().base and backend.channel.robot().joints,
        timeout,
        "tf and joint_states through the adapter",
    )


def wait_idle(backend, timeout: float, what: str, step_s: float = 0.02) -> None:
    """Step a backend in this thread (as the bridge does) until its primitive is over."""
    deadline = time.monotonic() + timeout
    while backend.state().primitive is not None:
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}: {backend.state()}")
        backend.step(step_s)
        time.sleep(step_s)


@pytest.fixture(scope="module")
def ros_master(tmp_path_factory):
    """One roscore per test module (a fresh fake Fetch per test is enough isolation)."""
    master = RosMaster(tmp_path_factory.mktemp("ros_home"))
    yield master
    master.stop()


def use_master(monkeypatch, master: RosMaster) -> None:
    """Point this process (and the adapters and bridges it starts) at `master`."""
    for name in ("ROS_MASTER_URI", "ROS_HOME", "ROS_LOG_DIR", "ROS_HOSTNAME"):
        monkeypatch.setenv(name, master.env[name])
