"""RosBackend's planning and controllers against a fake channel (no ROS): a unit test double of the
adapter that integrates the commanded velocities like the fake Fetch node does."""

from __future__ import annotations

import time

import pytest

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.vocabulary import Primitive
from robot_bridge.ros.backend import RosBackend
from robot_bridge.ros.channel import RobotObservation
from robot_bridge.ros.config import RosConfig, RosConfigError, load_ros_config
from robot_bridge.sim.fetch import Phase

DT = 0.02


class FakeChannel:
    """Integrates the last move command each `advance(dt)`; `halt` zeroes it."""

    alive = True

    def __init__(self, config: RosConfig):
        self.config = config
        self.base = [config.storage_x, 3.2, config.heading_to_participant]
        self.joints = list(config.arm_poses["tuck"])
        self.command = {"v": 0.0, "w": 0.0, "arm": [0.0] * len(self.joints)}
        self.sent: list[dict] = []
        self.gripper_done = -1
        self.gripper_finishes = True  # False: goals stay running until cancelled

    def send(self, message: dict) -> None:
        self.sent.append(message)
        if message["op"].startswith("gripper"):
            if message["op"] == "gripper" and self.gripper_finishes:
                self.gripper_done = message["id"]
            return
        self.command = message if message["op"] == "move" else {"v": 0.0, "w": 0.0, "arm": [0.0] * 7}

    def advance(self, dt: float) -> None:
        import math

        x, y, yaw = self.base
        yaw += self.command["w"] * dt
        self.base = [
            x + self.command["v"] * math.cos(yaw) * dt,
            y + self.command["v"] * math.sin(yaw) * dt,
            yaw,
        ]
        self.joints = [q + v * dt for q, v in zip(self.joints, self.command["arm"], strict=True)]

    def robot(self) -> RobotObservation:
        return RobotObservation(
            tuple(self.base), None, tuple(self.joints), time.monotonic(), self.gripper_done
        )

    def body_pose(self):
        return [0.0] * 100, 1

    def close(self) -> None:
        pass


@pytest.fixture
def rig():
    config = RosConfig(max_linear=1.0, max_angular=2.0, max_joint_speed=2.0, gain=6.0, exchange_s=0.1)
    channel = FakeChannel(config)
    return RosBackend(config, channel), channel, config


def advance(backend, channel, steps: int) -> None:
    for _ in range(steps):
        backend.step(DT)
        channel.advance(DT)


def run(backend, channel, steps: int = 2000) -> None:
    for _ in range(steps):
        if backend.state().primitive is None:
            return
        backend.step(DT)
        channel.advance(DT)
    raise AssertionError(f"still running: {backend.state()}")


def test_ros_reverse_twice_goes_on_to_the_goal(rig):
    backend, channel, config = rig
    backend.execute(Primitive.APPROACH, Otp.LEFT)
    advance(backend, channel, 40)
    backend.reverse()
    advance(backend, channel, 5)
    assert backend.state().base_status is BaseStatus.TO_OPERATOR
    backend.reverse()
    run(backend, channel)
    assert channel.base[0] == pytest.approx(config.participant_x, abs=2 * config.position_tolerance)
    assert backend.phase() is Phase.AT_PARTICIPANT


def test_ros_reverse_to_the_start_cancels_the_primitive(rig):
    backend, channel, config = rig
    backend.execute(Primitive.APPROACH, Otp.LEFT)
    advance(backend, channel, 40)
    backend.reverse()
    run(backend, channel)
    assert channel.base[0] == pytest.approx(config.storage_x, abs=2 * config.position_tolerance)
    assert (backend.phase(), backend.state().status) == (Phase.AT_STORAGE, Status.ROTATE_TO_PARTICIPANT)


def test_ros_hold_sends_halt_at_once_and_on_every_step(rig):
    backend, channel, _ = rig
    backend.execute(Primitive.APPROACH, Otp.MIDDLE)
    backend.step(DT)
    backend.hold()
    assert channel.sent[-1] == {"op": "halt"}
    backend.step(DT)
    assert channel.sent[-1] == {"op": "halt"} and backend.state().held
    assert backend.state().arm_status is ArmStatus.STATIONARY


def test_ros_stale_observation_halts_the_running_segment(rig):
    backend, channel, _ = rig
    backend.execute(Primitive.APPROACH, Otp.MIDDLE)
    channel.robot = lambda: RobotObservation((0.0, 0.0, 0.0), None, (0.0,) * 7, time.monotonic() - 5)
    backend.step(DT)
    assert channel.sent[-1] == {"op": "halt"}


def test_ros_config_file_overrides_defaults_and_rejects_mistakes_in_one_line(tmp_path):
    good = tmp_path / "ok.toml"
    good.write_text('[ros]\nbody_pose_type = "pose_array"\narm_poses = { middle = [0, 0, 0, 1, 0, 1, 0] }\n')
    config = load_ros_config(good)
    assert config.body_pose_type == "pose_array" and config.arm_poses["middle"] == (0, 0, 0, 1, 0, 1, 0)
    assert config.arm_poses["tuck"] == RosConfig().arm_poses["tuck"]
    cases = {
        "[ros]\nbase_topic = 'x'\n": "unknown setting 'base_topic'",
        "[ros]\nbody_pose_type = 'json'\n": "body_pose_type 'json'",
        "[ros]\narm_poses = { left = [1, 2] }\n": "arm_poses.left: expected 7 finite joint angles",
        "[ros]\nmax_linear = 0\n": "max_linear 0: expected > 0",
        "[ros\n": "not TOML",
    }
    for text, message in cases.items():
        path = tmp_path / "bad.toml"
        path.write_text(text)
        with pytest.raises(RosConfigError, match=message) as info:
            load_ros_config(path)
        assert "\n" not in str(info.value)
    with pytest.raises(RosConfigError, match="missing.toml"):
        load_ros_config(tmp_path / "missing.toml")


def test_ros_config_examples_in_docs_robots_load(tmp_path):
    """Every ```toml ros block in docs/ROBOTS.md is a valid ROS backend config (server settings blocks
    are plain ```toml and checked by tests/test_docs.py)."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "ROBOTS.md").read_text()
    blocks = re.findall(r"```toml ros\n(.*?)```", text, re.S)
    assert blocks
    for i, block in enumerate(blocks):
        path = tmp_path / f"ros{i}.toml"
        path.write_text(block)
        load_ros_config(path)


def test_ros_storage_exchange_opens_then_closes_the_gripper_and_a_hold_resends_the_goal(rig):
    backend, channel, config = rig
    backend._phase = Phase.AT_STORAGE_DESK  # as after a RETRACT
    channel.gripper_finishes = False
    backend.execute(Primitive.STORAGE_EXCHANGE, None)
    goals = lambda: [m for m in channel.sent if m["op"] == "gripper"]  # noqa: E731
    for _ in range(2000):
        if goals():
            break
        backend.step(DT)
        channel.advance(DT)
    assert goals()[-1]["position"] == config.gripper_open
    backend.hold()
    assert channel.sent[-1] == {"op": "gripper_cancel"}
    backend.resume()
    channel.gripper_finishes = True
    backend.step(DT)
    assert [g["id"] for g in goals()] == [1, 2]  # a fresh goal after the cancelled one
    run(backend, channel)
    assert [g["position"] for g in goals()] == [
        config.gripper_open,
        config.gripper_open,
        config.gripper_closed,
    ]
    assert backend.phase() is Phase.AT_STORAGE
