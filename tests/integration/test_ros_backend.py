"""The ROS backend against a real roscore, the rospy adapter and the fake Fetch node (all real processes)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.vocabulary import Primitive
from robot_bridge.backend import BackendRefusal
from robot_bridge.lab import OTP_GOALS, TUCKED_GRIPPER
from robot_bridge.ros.backend import RosBackend
from robot_bridge.ros.config import load_ros_config
from robot_bridge.sim.fetch import Phase
from tests.integration import ros_rig
from tests.integration.bridge_rig import wait_until
from tests.integration.ros_rig import (
    FakeFetchProcess,
    use_master,
    wait_idle,
    wait_observed,
    write_test_config,
)

pytestmark = [pytest.mark.integration, pytest.mark.slow]
ros_master = ros_rig.ros_master  # the module-scoped roscore fixture
# The backend stops a segment once the measured error is within tolerance; the robot then still moves
# for the last command's lifetime (one report + one command period, ~40 ms) at no more than gain x
# tolerance, so it ends within twice the tolerance.
SLACK = 2.0


@pytest.fixture
def ros_setup(ros_master, tmp_path, monkeypatch):
    """(backend, fake Fetch, config): a fresh fake Fetch at the storage desk and a RosBackend on it."""
    use_master(monkeypatch, ros_master)
    path = write_test_config(tmp_path)
    fake = FakeFetchProcess(ros_master, path)
    backend = None
    try:
        config = load_ros_config(path)
        backend = RosBackend.create(config)
        wait_observed(backend)
        yield backend, fake, config
    finally:
        if backend is not None:
            backend.close()
        fake.stop()


def test_ros_backend_runs_a_whole_episode_on_the_fake_fetch(ros_setup):
    backend, fake, config = ros_setup
    tol = config.position_tolerance * SLACK
    assert backend.state().base_x == pytest.approx(config.storage_x, abs=tol)

    backend.execute(Primitive.APPROACH, Otp.LEFT)
    backend.step(0.02)
    moving = backend.state()
    assert (moving.primitive, moving.status, moving.episode) == (Primitive.APPROACH, Status.TO_PARTICIPANT, 1)
    wait_idle(backend, 20.0, "APPROACH")
    at = backend.state()
    assert at.base_x == pytest.approx(config.participant_x, abs=tol)
    assert at.base_theta == pytest.approx(config.heading_to_participant, abs=config.heading_tolerance * SLACK)
    assert backend.phase() is Phase.AT_PARTICIPANT

    backend.execute(Primitive.REACH, None)  # the OTP chosen with APPROACH stays
    backend.step(0.02)
    assert backend.state().arm_status is ArmStatus.REACHING
    wait_idle(backend, 20.0, "REACH")
    reached = backend.state()
    assert reached.gripper[:3] == pytest.approx(OTP_GOALS[Otp.LEFT][0], abs=0.02)
    assert reached.handover_goal[:3] == OTP_GOALS[Otp.LEFT][0] and reached.otp is Otp.LEFT

    backend.execute(Primitive.RETRACT, None)
    wait_idle(backend, 30.0, "RETRACT")
    back = backend.state()
    assert back.base_x == pytest.approx(config.storage_x, abs=tol)
    assert back.base_theta == pytest.approx(config.heading_to_storage, abs=config.heading_tolerance * SLACK)
    assert back.gripper[:3] == pytest.approx(TUCKED_GRIPPER, abs=0.02)
    assert (backend.phase(), back.status) == (Phase.AT_STORAGE_DESK, Status.TO_OPERATOR)

    backend.execute(Primitive.STORAGE_EXCHANGE, None)
    wait_idle(backend, 30.0, "STORAGE_EXCHANGE")
    ready = backend.state()
    assert ready.base_theta == pytest.approx(
        config.heading_to_participant, abs=config.heading_tolerance * SLACK
    )
    assert (backend.phase(), ready.status) == (Phase.AT_STORAGE, Status.ROTATE_TO_PARTICIPANT)
    assert fake.commands("jog") and fake.commands("twist")
    assert [g["values"] for g in fake.commands("gripper")] == [[config.gripper_open], [config.gripper_closed]]

    keypoints = backend.pose()  # the fake Fetch's simulated participant on /body_pose
    assert keypoints is not None and keypoints.shape == (25, 4) and np.isfinite(keypoints).all()
    assert keypoints[:, 3].max() > 0.5  # visibility


def test_ros_backend_refuses_a_primitive_in_the_wrong_place(ros_setup):
    backend, _, _ = ros_setup
    with pytest.raises(BackendRefusal, match="REACH needs the robot at the participant"):
        backend.execute(Primitive.REACH, Otp.MIDDLE)
    assert backend.state().primitive is None


def test_ros_hold_publishes_zero_velocity_at_once_and_resume_finishes(ros_setup):
    backend, fake, config = ros_setup
    backend.execute(Primitive.APPROACH, Otp.MIDDLE)
    wait_until(
        lambda: backend.step(0.02) or backend.state().base_status is BaseStatus.TO_PARTICIPANT,
        10.0,
        "the base driving",
        poll=0.02,
    )
    wait_until(lambda: backend.step(0.02) or backend.state().base_linear != 0, 5.0, "speed", poll=0.02)
    held_at = time.time()
    backend.hold()
    zero = wait_until(lambda: fake.zero_twist_since(held_at), 1.0, "a zero Twist on the base topic")
    assert zero["t"] - held_at < 0.2
    state = backend.state()
    assert state.held and state.base_linear == 0 and state.base_status is BaseStatus.STATIONARY
    x_held = state.base_x
    for _ in range(15):  # held: the bridge keeps stepping, the base stays put
        backend.step(0.02)
        time.sleep(0.02)
    assert backend.state().base_x == pytest.approx(x_held, abs=0.02)
    assert not math.isclose(x_held, config.participant_x, abs_tol=0.05)

    backend.resume()
    wait_idle(backend, 20.0, "the resumed APPROACH")
    assert backend.state().base_x == pytest.approx(
        config.participant_x, abs=config.position_tolerance * SLACK
    )


def test_ros_reverse_drives_back_to_the_start_and_estop_halts(ros_setup):
    backend, fake, config = ros_setup
    backend.execute(Primitive.APPROACH, Otp.RIGHT)
    wait_until(
        lambda: backend.step(0.02) or backend.state().base_x < config.storage_x - 0.3,
        10.0,
        "0.3 m",
        poll=0.02,
    )
    backend.reverse()
    backend.step(0.02)
    assert backend.state().base_status is BaseStatus.TO_OPERATOR  # driving backwards toward storage
    wait_idle(backend, 20.0, "the reversed APPROACH")
    assert backend.state().base_x == pytest.approx(config.storage_x, abs=config.position_tolerance * SLACK)
    assert backend.phase() is Phase.AT_STORAGE

    backend.execute(Primitive.APPROACH, Otp.RIGHT)  # allowed again: the robot is back at storage
    wait_until(lambda: backend.step(0.02) or backend.state().base_linear != 0, 10.0, "driving", poll=0.02)
    stopped_at = time.time()
    backend.stop()
    wait_until(lambda: fake.zero_twist_since(stopped_at), 1.0, "a zero Twist after the e-stop")
    assert backend.state().primitive is None
    backend.reset()
    assert backend.phase() is Phase.AT_STORAGE


def test_ros_adapter_stops_the_robot_when_the_bridge_goes_quiet(ros_setup):
    backend, fake, config = ros_setup
    backend.execute(Primitive.APPROACH, Otp.MIDDLE)
    wait_until(lambda: backend.step(0.02) or backend.state().base_linear != 0, 10.0, "driving", poll=0.02)
    quiet_at = time.time()  # no more steps: the bridge is hung
    zero = wait_until(lambda: fake.zero_twist_since(quiet_at), 2.0, "the adapter's own zero Twist")
    assert zero["t"] - quiet_at < config.command_timeout_s + 0.2
