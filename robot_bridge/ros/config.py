"""`RosConfig`: topics, frames, lab geometry and speeds of the ROS backend, with Fetch defaults.

Standard library only: the ROS-side processes (`adapter.py`, `fake_fetch.py`) load the same file under
`/usr/bin/python3`. A TOML file overrides any field (docs/ROBOTS.md, "Configuration").
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

FETCH_ARM_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "upperarm_roll_joint",
    "elbow_flex_joint",
    "forearm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
)
# Joint configurations (rad, FETCH_ARM_JOINTS order). `tuck` is fetch_teleop's tuck pose; the others are
# starting points to calibrate on your robot so that gripper_link ends at the OTP goals of robot_bridge/lab.py.
FETCH_ARM_POSES = {
    "tuck": (1.32, 1.40, -0.2, 1.72, 0.0, 1.66, 0.0),
    "middle": (0.0, -0.30, 0.0, 1.20, 0.0, 0.65, 0.0),
    "left": (0.45, -0.30, 0.0, 1.20, 0.0, 0.65, 0.0),
    "right": (-0.45, -0.30, 0.0, 1.20, 0.0, 0.65, 0.0),
    "exchange": (0.0, -0.10, 0.0, 1.45, 0.0, 0.40, 0.0),
}
BODY_POSE_TYPES = ("float32_multiarray", "pose_array")
# camera name (docs/PROTOCOL.md `CameraFrame`) -> sensor_msgs/CompressedImage topic: the published study's two
FETCH_CAMERAS = {"head": "/head_camera/rgb/image_rect_color/compressed", "room": "/global_camera/compressed"}


class RosConfigError(ValueError):
    """A ROS backend config file or value is wrong; the message names the field."""


@dataclass(frozen=True)
class RosConfig:
    node_name: str = "handover_bridge"
    ros_python: str = "/usr/bin/python3"  # the interpreter that imports rospy (runs adapter.py)
    # topics and frames (the published system's names)
    base_command_topic: str = "/base_controller/command"  # geometry_msgs/Twist
    arm_command_topic: str = "/arm_controller/joint_velocity/command"  # control_msgs/JointJog
    joint_states_topic: str = "/joint_states"  # sensor_msgs/JointState
    body_pose_topic: str = "/body_pose"  # 25 BlazePose keypoints, see body_pose_type
    body_pose_type: str = "float32_multiarray"  # or pose_array (geometry_msgs/PoseArray)
    gripper_action: str = "/gripper_controller/gripper_action"  # control_msgs/GripperCommandAction; "" = none
    gripper_open: float = 0.10  # m between the fingers
    gripper_closed: float = 0.0
    gripper_effort: float = 60.0  # N, max_effort of every goal
    map_frame: str = "map"
    base_frame: str = "base_link"
    gripper_frame: str = "gripper_link"
    arm_joints: tuple[str, ...] = FETCH_ARM_JOINTS
    arm_poses: dict[str, tuple[float, ...]] = field(default_factory=lambda: dict(FETCH_ARM_POSES))
    cameras: dict[str, str] = field(default_factory=lambda: dict(FETCH_CAMERAS))  # {} = forward none
    camera_max_hz: float = 5.0  # the adapter passes at most this many frames per camera and second
    # lab geometry in the map frame (robot_bridge/lab.py has the published headings)
    storage_x: float = -0.40
    participant_x: float = -1.85
    heading_to_participant: float = -3.07
    heading_to_storage: float = 0.15
    # speeds and tolerances
    max_linear: float = 0.4  # m/s
    max_angular: float = 0.8  # rad/s
    max_joint_speed: float = 0.6  # rad/s, fastest joint
    gain: float = 2.0  # 1/s: proportional gain of every controller
    position_tolerance: float = 0.01  # m
    heading_tolerance: float = 0.01  # rad
    joint_tolerance: float = 0.01  # rad
    exchange_s: float = 3.0  # gripper held at the experimenter during STORAGE_EXCHANGE
    command_rate_hz: float = 50.0  # velocity commands while a segment runs (and zeros while held)
    command_timeout_s: float = 0.25  # the adapter publishes zero velocity after this much bridge silence
    startup_timeout_s: float = 20.0  # master reachable, node up, first tf

    def __post_init__(self) -> None:
        if self.body_pose_type not in BODY_POSE_TYPES:
            raise RosConfigError(f"body_pose_type {self.body_pose_type!r}: expected one of {BODY_POSE_TYPES}")
        if len(self.arm_joints) == 0:
            raise RosConfigError("arm_joints: empty")
        for name in ("tuck", "middle", "left", "right", "exchange"):
            pose = self.arm_poses.get(name)
            if pose is None:
                raise RosConfigError(f"arm_poses.{name}: missing")
            if len(pose) != len(self.arm_joints) or not all(math.isfinite(v) for v in pose):
                raise RosConfigError(f"arm_poses.{name}: expected {len(self.arm_joints)} finite joint angles")
        for name in ("max_linear", "max_angular", "max_joint_speed", "gain", "command_rate_hz"):
            if not getattr(self, name) > 0:
                raise RosConfigError(f"{name} {getattr(self, name)}: expected > 0")
        for name, topic in self.cameras.items():
            if not (0 < len(name) <= 32 and all(c.isascii() and (c.isalnum() or c in "-_") for c in name)):
                raise RosConfigError(f"cameras: name {name!r} must be 1-32 characters of A-Z a-z 0-9 _ -")
            if not (isinstance(topic, str) and topic.startswith("/")):
                raise RosConfigError(f"cameras.{name}: topic {topic!r} must be an absolute ROS name")
        if not 0.1 <= self.camera_max_hz <= 30.0:
            raise RosConfigError(f"camera_max_hz {self.camera_max_hz}: expected 0.1-30")
        if not 0.05 <= self.command_timeout_s <= 0.45:
            raise RosConfigError(f"command_timeout_s {self.command_timeout_s}: expected 0.05-0.45 s")

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_dict(cls, values: dict, where: str = "config") -> RosConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise RosConfigError(f"{where}: unknown setting {unknown[0]!r}")
        values = dict(values)
        if "arm_joints" in values:
            values["arm_joints"] = tuple(values["arm_joints"])
        if "arm_poses" in values:
            poses = dict(FETCH_ARM_POSES)
            poses.update({k: tuple(v) for k, v in values["arm_poses"].items()})
            values["arm_poses"] = poses
        if "cameras" in values and not isinstance(values["cameras"], dict):
            raise RosConfigError(f"{where}: cameras must be a table of name = topic")
        try:
            return cls(**values)
        except TypeError as exc:
            raise RosConfigError(f"{where}: {exc}") from None


def load_ros_config(path: Path | None) -> RosConfig:
    """Fetch defaults, overridden by the `[ros]` table (or top-level keys) of a TOML file."""
    if path is None:
        return RosConfig()
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise RosConfigError(f"ROS config {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise RosConfigError(f"ROS config {path}: not TOML: {exc}") from None
    return RosConfig.from_dict(data.get("ros", data), where=f"ROS config {path}")
