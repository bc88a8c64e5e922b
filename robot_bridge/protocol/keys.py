"""Zenoh key expressions of the robot link, each a function of the robot id (`handover/v1/robot/<id>/...`)."""

from __future__ import annotations

from robot_bridge.protocol.base import PREFIX, ProtocolError
from robot_bridge.protocol.camera_frame import check_camera_name


def _check_id(kind: str, ident: str) -> str:
    if not ident or any(ch in ident for ch in "/*$?#") or ident != ident.strip():
        raise ValueError(f"{kind} id {ident!r} must be a non-empty key chunk without '/', '*', '$', '?', '#'")
    return ident


def robot_prefix(robot_id: str) -> str:
    return f"{PREFIX}/robot/{_check_id('robot', robot_id)}"


def pose_key(robot_id: str) -> str:
    """robot -> server: binary `PoseFrame`s of the participant (10-30 Hz)."""
    return f"{robot_prefix(robot_id)}/pose"


def state_key(robot_id: str) -> str:
    """robot -> server: JSON `RobotState`."""
    return f"{robot_prefix(robot_id)}/state"


def command_key(robot_id: str) -> str:
    """server -> robot: JSON `PrimitiveCommand` / `ControlCommand` (secure these with access control)."""
    return f"{robot_prefix(robot_id)}/cmd"


def heartbeat_key(robot_id: str) -> str:
    """server -> robot: JSON `Heartbeat`."""
    return f"{robot_prefix(robot_id)}/heartbeat"


def ack_key(robot_id: str) -> str:
    """robot -> server: JSON `CommandAck`, one per command received."""
    return f"{robot_prefix(robot_id)}/ack"


def event_key(robot_id: str) -> str:
    """robot -> server: JSON `ProgressEvent`s (started, progress, done, held...)."""
    return f"{robot_prefix(robot_id)}/event"


def info_key(robot_id: str) -> str:
    """Queryable served by the robot; replies with a JSON `RobotInfo`."""
    return f"{robot_prefix(robot_id)}/info"


def robot_alive_key(robot_id: str) -> str:
    """Liveliness token declared by the robot's bridge while it runs."""
    return f"{robot_prefix(robot_id)}/alive"


def controller_alive_key(robot_id: str, server_id: str) -> str:
    """Liveliness token a server declares while it controls the robot."""
    return f"{robot_prefix(robot_id)}/controller/{_check_id('server', server_id)}"


def controllers_key(robot_id: str) -> str:
    """Key expression matching every controller token of a robot (the robot watches this)."""
    return f"{robot_prefix(robot_id)}/controller/*"


def bridge_instance_key(robot_id: str, instance: str) -> str:
    """Liveliness token of one bridge process (`<start ns>-<zenoh id>`): two bridges must not share a robot id."""
    return f"{robot_prefix(robot_id)}/bridge/{_check_id('instance', instance)}"


def bridge_instances_key(robot_id: str) -> str:
    """Key expression matching every bridge instance token of a robot."""
    return f"{robot_prefix(robot_id)}/bridge/*"


def camera_key(robot_id: str, camera: str) -> str:
    """robot -> server: binary `CameraFrame`s (compressed JPEG) of one camera, a few Hz, newest wins."""
    return f"{robot_prefix(robot_id)}/camera/{check_camera_name(camera)}"


def cameras_key(robot_id: str) -> str:
    """Key expression matching every camera of a robot (what a server subscribes to once it found the robot)."""
    return f"{robot_prefix(robot_id)}/camera/*"


def all_robots_alive_key() -> str:
    """Key expression matching every robot's liveliness token (for discovery)."""
    return f"{PREFIX}/robot/*/alive"


def robot_id_from_key(key: str) -> str:
    """The robot id in any key of this protocol (`handover/v1/robot/<id>/...`)."""
    parts = str(key).split("/")
    if len(parts) < 4 or "/".join(parts[:2]) != PREFIX or parts[2] != "robot":
        raise ProtocolError(f"key {key!r} is not under {PREFIX}/robot/<id>/")
    return parts[3]
