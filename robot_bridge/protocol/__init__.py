"""The wire protocol between a robot (bridge process) and the server: the single source.

Every Zenoh key expression, every message and the binary frame layouts are defined in this package and
re-exported here, so the bridge, the server and the docs (docs/PROTOCOL.md) import `robot_bridge.protocol`
alone. By concern:

- `base`: the protocol version, the key prefix, the timing limits, `ProtocolError`;
- `keys`: the key expressions, functions of the robot id;
- `messages`: the JSON messages (pydantic v2 models: frozen, extra fields forbidden, a `type` literal), the
  two discriminated unions and their strict parsers, `new_command`;
- `pose_frame`: the binary `PoseFrame` (the bulk of the traffic: a fixed little-endian layout);
- `camera_frame`: the binary `CameraFrame` (one JPEG of one camera).

Nothing is pickled.
"""

from __future__ import annotations

from robot_bridge.lab import Pose7
from robot_bridge.protocol.base import (
    HEARTBEAT_PERIOD_S,
    HEARTBEAT_TIMEOUT_S,
    MAX_CLOCK_SKEW_S,
    MAX_COMMAND_AGE_S,
    PREFIX,
    PROTOCOL_VERSION,
    ProtocolError,
)
from robot_bridge.protocol.camera_frame import (
    CAMERA_ENCODINGS,
    CAMERA_HEADER,
    CAMERA_HEADER_SIZE,
    CAMERA_MAGIC,
    CAMERA_MAX_BYTES,
    CAMERA_NAME_MAX,
    CameraFrame,
    check_camera_name,
)
from robot_bridge.protocol.keys import (
    ack_key,
    all_robots_alive_key,
    bridge_instance_key,
    bridge_instances_key,
    camera_key,
    cameras_key,
    command_key,
    controller_alive_key,
    controllers_key,
    event_key,
    heartbeat_key,
    info_key,
    pose_key,
    robot_alive_key,
    robot_id_from_key,
    robot_prefix,
    state_key,
)
from robot_bridge.protocol.messages import (
    ROBOT_TO_SERVER,
    SERVER_TO_ROBOT,
    BridgeCounters,
    Command,
    CommandAck,
    ControlCommand,
    EventKind,
    Heartbeat,
    HoldReason,
    JsonMessage,
    PrimitiveCommand,
    ProgressEvent,
    RefusalReason,
    RobotInfo,
    RobotState,
    RobotToServer,
    ServerToRobot,
    new_command,
    parse_robot_message,
    parse_server_message,
)
from robot_bridge.protocol.pose_frame import (
    POSE_DTYPE_CODES,
    POSE_FLAG_DETECTED,
    POSE_FRAME_SIZES,
    POSE_HEADER,
    POSE_HEADER_SIZE,
    POSE_MAGIC,
    POSE_VALUES,
    PoseFrame,
)

# Every message class: docs/PROTOCOL.md must describe each one (tests check it).
MESSAGE_CLASSES: tuple[type, ...] = (
    PoseFrame,
    CameraFrame,
    RobotState,
    PrimitiveCommand,
    ControlCommand,
    Heartbeat,
    CommandAck,
    ProgressEvent,
    RobotInfo,
    BridgeCounters,
)

__all__ = [
    "CAMERA_ENCODINGS",
    "CAMERA_HEADER",
    "CAMERA_HEADER_SIZE",
    "CAMERA_MAGIC",
    "CAMERA_MAX_BYTES",
    "CAMERA_NAME_MAX",
    "HEARTBEAT_PERIOD_S",
    "HEARTBEAT_TIMEOUT_S",
    "MAX_CLOCK_SKEW_S",
    "MAX_COMMAND_AGE_S",
    "MESSAGE_CLASSES",
    "POSE_DTYPE_CODES",
    "POSE_FLAG_DETECTED",
    "POSE_FRAME_SIZES",
    "POSE_HEADER",
    "POSE_HEADER_SIZE",
    "POSE_MAGIC",
    "POSE_VALUES",
    "PREFIX",
    "PROTOCOL_VERSION",
    "PoseFrame",
    "ROBOT_TO_SERVER",
    "SERVER_TO_ROBOT",
    "BridgeCounters",
    "CameraFrame",
    "Command",
    "CommandAck",
    "ControlCommand",
    "EventKind",
    "Heartbeat",
    "HoldReason",
    "JsonMessage",
    "Pose7",
    "PrimitiveCommand",
    "ProgressEvent",
    "ProtocolError",
    "RefusalReason",
    "RobotInfo",
    "RobotToServer",
    "RobotState",
    "ServerToRobot",
    "ack_key",
    "all_robots_alive_key",
    "bridge_instance_key",
    "bridge_instances_key",
    "camera_key",
    "cameras_key",
    "check_camera_name",
    "command_key",
    "controller_alive_key",
    "controllers_key",
    "event_key",
    "heartbeat_key",
    "info_key",
    "new_command",
    "parse_robot_message",
    "parse_server_message",
    "pose_key",
    "robot_alive_key",
    "robot_id_from_key",
    "robot_prefix",
    "state_key",
]
