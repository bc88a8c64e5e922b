"""A ROS 1 bag of a session as a FACT session (`handover-console import SESSION.bag`).

`bag_reader.py` (under `/usr/bin/python3`, Debian's rosbag and tf2) samples the bag every 0.1 s; this
module turns the steps into FACT rows the way the published `bag_to_csv` pipeline laid them out:
base pose `map -> base_link` and gripper pose `base_link -> gripper_link` from tf, the 25 keypoints
of `/body_pose` (0 before the first message), the control inputs from the last base and arm commands,
and the statuses from the robot's motion through the phase state machine below. The OTP of an episode
is where its reach ended (gripper y); quality, type and emotion are not in a bag (N/A and 0).
docs/ROBOTS.md ("ROS bag import") has the rules.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.fact_session import FactSession
from policy.vocabulary import STEP_S
from robot_bridge.lab import BASE_MAX_SPEED, OTP_GOALS, TUCKED_GRIPPER
from robot_bridge.ros.config import RosConfig
from robot_bridge.sim.fetch import BASE_MAX_ANGULAR

LINEAR_MOVING = 0.02  # m/s of base motion between steps that counts as driving
ANGULAR_MOVING = 0.05  # rad/s that counts as rotating
JOINT_MOVING = 0.02  # rad/s of the arm's way to/from the tuck pose that counts as moving
OTP_SIDE_Y = 0.175  # gripper y beyond which a reach was to the LEFT (+) or RIGHT (-)


class BagImportError(ValueError):
    """The bag cannot be read or holds no session; the message says why in one line."""


def read_bag_steps(path: str | Path, config: RosConfig) -> list[dict]:
    from robot_bridge.ros.channel import PACKAGE_ROOT

    if not Path(path).is_file():
        raise BagImportError(f"{path}: no such file")
    env = {**os.environ, "PYTHONPATH": str(PACKAGE_ROOT)}
    cmd = [config.ros_python, "-m", "robot_bridge.ros.bag_reader", str(path), config.to_json()]
    try:
        run = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    except OSError as exc:
        raise BagImportError(f"{path}: cannot run {config.ros_python} (ROS 1 installed?): {exc}") from None
    lines = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    if run.returncode != 0 or (lines and "error" in lines[-1]):
        reason = lines[-1].get("error") if lines else (run.stderr.strip().splitlines() or ["failed"])[-1]
        raise BagImportError(f"{path}: not a readable ROS bag: {reason}")
    if not lines:
        raise BagImportError(f"{path}: the bag has no messages on the session's topics")
    return lines


def _base_status(prev, step, yaw_to_participant: float) -> BaseStatus:
    """From the base command when one is live (the intent, as the gamepad's), else from the tf motion."""
    v, w = step["twist"]
    base = step.get("base")
    if v or w:
        yaw = base[2] if base else yaw_to_participant
        if abs(v) >= LINEAR_MOVING:
            toward = v * math.cos(yaw - yaw_to_participant)
            return BaseStatus.TO_PARTICIPANT if toward > 0 else BaseStatus.TO_OPERATOR
        return BaseStatus.ROTATING if abs(w) >= ANGULAR_MOVING else BaseStatus.STATIONARY
    previous = prev.get("base")
    if previous is None or base is None:
        return BaseStatus.STATIONARY
    dx, dy = base[0] - previous[0], base[1] - previous[1]
    dyaw = math.atan2(math.sin(base[2] - previous[2]), math.cos(base[2] - previous[2]))
    if math.hypot(dx, dy) / STEP_S >= LINEAR_MOVING:
        toward = dx * math.cos(yaw_to_participant) + dy * math.sin(yaw_to_participant)
        return BaseStatus.TO_PARTICIPANT if toward > 0 else BaseStatus.TO_OPERATOR
    return BaseStatus.ROTATING if abs(dyaw) / STEP_S >= ANGULAR_MOVING else BaseStatus.STATIONARY


def _arm_status(prev, step, tuck) -> ArmStatus:
    """Away from the tuck pose: REACHING; toward it: TUCKING. From the arm command when one is live."""
    q = step.get("q")
    if q is None:
        return ArmStatus.STATIONARY
    if any(step["arm"]):
        change = sum(v * (x - t) for v, x, t in zip(step["arm"], q, tuck, strict=True)) / max(
            math.dist(q, tuck), 1e-9
        )
    elif prev.get("q") is not None:
        change = (math.dist(q, tuck) - math.dist(prev["q"], tuck)) / STEP_S
    else:
        return ArmStatus.STATIONARY
    if abs(change) < JOINT_MOVING:
        return ArmStatus.STATIONARY
    return ArmStatus.REACHING if change > 0 else ArmStatus.TUCKING


def _next_status(status: Status, base: BaseStatus, arm: ArmStatus) -> Status:
    """The published phase order (FACT_FORMAT: TO PARTICIPANT ... ROTATE TO PARTICIPANT)."""
    if base is BaseStatus.TO_PARTICIPANT and status in (
        Status.ROTATE_TO_PARTICIPANT,
        Status.OPERATOR_HANDOVER,
    ):
        return Status.TO_PARTICIPANT
    if status is Status.TO_PARTICIPANT and arm is ArmStatus.REACHING:
        return Status.PARTICIPANT_HANDOVER
    if status in (Status.TO_PARTICIPANT, Status.PARTICIPANT_HANDOVER) and base is BaseStatus.ROTATING:
        return Status.ROTATE_TO_OPERATOR
    if status is Status.ROTATE_TO_OPERATOR and base is BaseStatus.TO_OPERATOR:
        return Status.TO_OPERATOR
    if status is Status.TO_OPERATOR and arm is ArmStatus.REACHING:
        return Status.OPERATOR_HANDOVER
    if status in (Status.TO_OPERATOR, Status.OPERATOR_HANDOVER) and base is BaseStatus.ROTATING:
        return Status.ROTATE_TO_PARTICIPANT
    return status


def _otp_of(y: float) -> Otp:
    return Otp.LEFT if y > OTP_SIDE_Y else Otp.RIGHT if y < -OTP_SIDE_Y else Otp.MIDDLE


def session_from_steps(name: str, steps: list[dict], config: RosConfig) -> FactSession:
    """FACT rows from the bag's steps, from the first step with the base pose and the arm joints known."""
    first = next((i for i, s in enumerate(steps) if s.get("base") and s.get("q")), None)
    if first is None:
        raise BagImportError(
            f"{name}: no tf {config.map_frame}->{config.base_frame} with {config.joint_states_topic} in the bag"
        )
    steps = steps[first:]
    session = FactSession.empty(name, len(steps))
    session.time = np.array([STEP_S * i for i in range(len(steps))])  # as the published files: 0.1 * i
    tuck = config.arm_poses["tuck"]
    status, episode, started = Status.ROTATE_TO_PARTICIPANT, 0, False
    otp_by_episode: dict[int, Otp] = {}
    reach_y: float | None = None
    prev = steps[0]
    tucked = (*TUCKED_GRIPPER, 0.0, 0.0, 0.0, 1.0)
    for i, step in enumerate(steps):
        base = _base_status(prev, step, config.heading_to_participant)
        arm = _arm_status(prev, step, tuck)
        new = _next_status(status, base, arm)
        if new is Status.TO_PARTICIPANT and status is not Status.TO_PARTICIPANT:
            episode += int(started)  # FACT counts episodes from 0
            started, reach_y = True, None
        status = new
        grip = step.get("grip") or tucked
        if status is Status.PARTICIPANT_HANDOVER and arm is ArmStatus.REACHING:
            reach_y = grip[1]  # where the reach at the participant ends decides the OTP
        if reach_y is not None:
            otp_by_episode[episode] = _otp_of(reach_y)
        session.episode[i] = episode
        session.categories[i, 0] = status.code
        session.categories[i, 3] = arm.code
        session.categories[i, 4] = base.code
        v, w = step["twist"]
        fastest = max((abs(x) for x in step["arm"]), default=0.0) / config.max_joint_speed
        arm_input = fastest if arm is not ArmStatus.TUCKING else -fastest
        b = step.get("base") or (0.0, 0.0, 0.0)
        row = [
            max(-1.0, min(1.0, v / BASE_MAX_SPEED)),
            max(-1.0, min(1.0, w / BASE_MAX_ANGULAR)),
            max(-1.0, min(1.0, arm_input)),
            *b,
            *grip,
        ]
        session.numeric[i, : len(row)] = row
        if step.get("pose") is not None:
            session.pose[i] = step["pose"]
        prev = step
    for i in range(len(steps)):  # the OTP reached, on every row of its episode (N/A if none)
        otp = otp_by_episode.get(int(session.episode[i]))
        if otp is not None:
            session.categories[i, 5] = otp.code
            position, quaternion = OTP_GOALS[otp]
            session.numeric[i, 13:20] = (*position, *quaternion)
    return session


def bag_to_fact_session(path: str | Path, config: RosConfig | None = None) -> FactSession:
    config = config or RosConfig()
    return session_from_steps(Path(path).stem, read_bag_steps(path, config), config)


@contextlib.contextmanager
def fact_file_for(path: str | Path, config: RosConfig | None = None) -> Iterator[Path]:
    """`path` itself for a FACT CSV; for a `.bag`, a temporary FACT CSV of the same stem (the session's
    name and participant code come from it), removed afterwards."""
    path = Path(path)
    if path.suffix != ".bag":
        yield path
        return
    from policy.fact_csv import write_fact_csv

    session = bag_to_fact_session(path, config)
    with tempfile.TemporaryDirectory(prefix="bag-import-") as tmp:
        out = Path(tmp) / f"{path.stem}.csv"
        write_fact_csv(session, out)
        yield out
