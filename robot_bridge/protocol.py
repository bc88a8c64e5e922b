"""The wire protocol between a robot (bridge process) and the server: the single source.

Every Zenoh key expression, every message and the binary pose-frame layout live
here; the bridge, the server and the docs (docs/PROTOCOL.md) all follow this
module. JSON messages are pydantic v2 models (frozen, extra fields forbidden,
a `type` literal); pose frames use a fixed little-endian binary layout because
they are the bulk of the traffic. Nothing is pickled.
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass
from enum import Enum
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.keypoints import NUM_KEYPOINTS, VALUES_PER_KEYPOINT
from robot_bridge.primitives import Control, Primitive

PROTOCOL_VERSION = 1
PREFIX = f"handover/v{PROTOCOL_VERSION}"

# A command older than this (by its `issued_at`) is refused even if its own expiry is later.
MAX_COMMAND_AGE_S = 0.5
# Servers send a heartbeat this often.
HEARTBEAT_PERIOD_S = 0.1
# The robot holds a moving primitive if no command or heartbeat arrived for this long.
# 0.3 s (three missed beats), not 0.5 s: with detection at 0.3 s and a 20 ms safety
# tick the robot is held within 0.5 s of the server's last sign of life.
HEARTBEAT_TIMEOUT_S = 0.3
# A command stamped further than this in the robot's future means the clocks disagree.
MAX_CLOCK_SKEW_S = 1.0


class ProtocolError(ValueError):
    """A payload is not a valid message of this protocol; the text says what was wrong.

    `reason` is a short stable label of the problem (e.g. `seq: int_type`, `pose: size`), without the
    payload's values: receivers count and rate-limit their logs per (robot, reason).
    """

    def __init__(self, message: str, reason: str | None = None):
        super().__init__(message)
        self.reason = reason or message


# ---------------------------------------------------------------- key expressions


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


# ---------------------------------------------------------------- JSON messages


class RefusalReason(str, Enum):
    EXPIRED = "EXPIRED"  # now > expires_at, or older than MAX_COMMAND_AGE_S
    OUT_OF_ORDER = "OUT_OF_ORDER"  # seq not above the last accepted seq from that sender
    CLOCK_SKEW = "CLOCK_SKEW"  # issued further in the robot's future than MAX_CLOCK_SKEW_S
    ESTOP_LATCHED = "ESTOP_LATCHED"  # e-stop active: only RESET is accepted
    NOT_POSSIBLE = "NOT_POSSIBLE"  # the backend cannot do it in the current phase
    UNSUPPORTED = "UNSUPPORTED"  # this backend never does it (e.g. replay cannot execute)


class EventKind(str, Enum):
    STARTED = "STARTED"
    PROGRESS = "PROGRESS"
    DONE = "DONE"
    HELD = "HELD"
    RESUMED = "RESUMED"
    REVERSED = "REVERSED"
    ESTOPPED = "ESTOPPED"
    RESET = "RESET"


class HoldReason(str, Enum):
    OPERATOR = "OPERATOR"  # a HOLD command
    SERVER_LOST = "SERVER_LOST"  # the last controller liveliness token disappeared
    HEARTBEAT_STALE = "HEARTBEAT_STALE"  # no command or heartbeat within HEARTBEAT_TIMEOUT_S
    ESTOP = "ESTOP"


class _Message(BaseModel):
    # Strict on the wire (see `_parse`): no "5" for an int, no 1 for a bool; and never Infinity or NaN.
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    def to_bytes(self) -> bytes:
        return self.model_dump_json().encode()


Pose7 = tuple[float, float, float, float, float, float, float]


class RobotState(_Message):
    """robot -> server on `state_key`: the robot as FACT logs it, plus the bridge's safety state."""

    type: Literal["robot_state"] = "robot_state"
    robot_id: str
    seq: int = Field(ge=0)
    stamp: float  # robot wall clock, s since the Unix epoch
    t: float  # backend time (simulated or recorded session time), s
    episode: int
    status: Status | None
    arm_status: ArmStatus | None
    base_status: BaseStatus | None
    otp: Otp | None
    base_linear: float
    base_angular: float
    arm_linear: float
    base_x: float
    base_y: float
    base_theta: float
    gripper: Pose7  # x, y, z, qx, qy, qz, qw in the base frame
    handover_goal: Pose7
    primitive: Primitive | None  # the running (or held) primitive
    progress: float = Field(ge=0.0, le=1.0)
    held: bool
    hold_reason: HoldReason | None = None
    estopped: bool = False
    controllers: int = Field(0, ge=0)  # live controller tokens the robot sees


class PrimitiveCommand(_Message):
    """server -> robot on `command_key`: start a primitive (with an OTP for APPROACH / REACH)."""

    type: Literal["primitive"] = "primitive"
    command_id: str = Field(min_length=1, max_length=64)
    sender: str = Field(min_length=1, max_length=64)  # server id; `seq` is ordered per sender
    seq: int = Field(ge=0)
    issued_at: float  # sender wall clock, s since the Unix epoch
    expires_at: float
    primitive: Primitive
    otp: Otp | None = None


class ControlCommand(_Message):
    """server -> robot on `command_key`: HOLD, RESUME, REVERSE, ESTOP or RESET."""

    type: Literal["control"] = "control"
    command_id: str = Field(min_length=1, max_length=64)
    sender: str = Field(min_length=1, max_length=64)
    seq: int = Field(ge=0)
    issued_at: float
    expires_at: float
    control: Control


class Heartbeat(_Message):
    """server -> robot on `heartbeat_key`, every ~0.1 s: the server is alive and announces its version."""

    type: Literal["heartbeat"] = "heartbeat"
    sender: str = Field(min_length=1, max_length=64)
    seq: int = Field(ge=0)
    sent_at: float
    protocol_version: int


class CommandAck(_Message):
    """robot -> server on `ack_key`: whether a command was accepted, and why not."""

    type: Literal["ack"] = "ack"
    robot_id: str
    command_id: str
    seq: int
    accepted: bool
    reason: RefusalReason | None = None
    detail: str = ""
    received_at: float


class ProgressEvent(_Message):
    """robot -> server on `event_key`: a primitive started, progressed, finished, was held..."""

    type: Literal["progress"] = "progress"
    robot_id: str
    kind: EventKind
    primitive: Primitive | None
    command_id: str | None = None
    progress: float = Field(ge=0.0, le=1.0)
    hold_reason: HoldReason | None = None
    stamp: float
    t: float


class BridgeCounters(_Message):
    """What the bridge has seen since it started (part of `RobotInfo`)."""

    type: Literal["bridge_counters"] = "bridge_counters"
    malformed: int = 0
    accepted: int = 0
    refused: int = 0
    heartbeats: int = 0
    heartbeats_ignored: int = 0  # valid heartbeats from a sender that holds no live controller token
    pose_frames: int = 0


class RobotInfo(_Message):
    """Reply of the robot's `info_key` queryable: identity, version and capabilities."""

    type: Literal["robot_info"] = "robot_info"
    robot_id: str
    protocol_version: int
    backend: str  # "sim", "replay", "ros", ...
    primitives: tuple[Primitive, ...]
    controls: tuple[Control, ...]
    pose_rate_hz: float
    pose_dtype: Literal["float32", "float64"]
    heartbeat_timeout_s: float
    counters: BridgeCounters


ServerMessage = Annotated[PrimitiveCommand | ControlCommand | Heartbeat, Field(discriminator="type")]
RobotMessage = Annotated[RobotState | CommandAck | ProgressEvent | RobotInfo, Field(discriminator="type")]
Command = PrimitiveCommand | ControlCommand

_SERVER_ADAPTER: TypeAdapter[ServerMessage] = TypeAdapter(ServerMessage)
_ROBOT_ADAPTER: TypeAdapter[RobotMessage] = TypeAdapter(RobotMessage)
_MAX_JSON_BYTES = 64 * 1024


def _parse(adapter: TypeAdapter, payload: bytes | str, what: str):
    if len(payload) > _MAX_JSON_BYTES:
        raise ProtocolError(f"{what}: payload of {len(payload)} bytes exceeds {_MAX_JSON_BYTES}", "too_large")
    try:
        # strict: JSON types must match exactly ("seq": "5" and "held": 1 are refused)
        return adapter.validate_json(payload, strict=True)
    except ValidationError as exc:
        errors = exc.errors()
        problems = "; ".join(f"{_where(err)}: {err['msg']}" for err in errors[:3])
        raise ProtocolError(f"{what}: {problems}", f"{_where(errors[0])}: {errors[0]['type']}") from None


def _where(err) -> str:
    # the discriminated union puts the message type first in `loc`; keep it (it says which message)
    return ".".join(str(p) for p in err["loc"]) or "<root>"


def parse_server_message(payload: bytes | str) -> PrimitiveCommand | ControlCommand | Heartbeat:
    """Decode a server -> robot JSON payload; raises `ProtocolError` naming the bad field."""
    return _parse(_SERVER_ADAPTER, payload, "server message")


def parse_robot_message(payload: bytes | str) -> RobotState | CommandAck | ProgressEvent | RobotInfo:
    """Decode a robot -> server JSON payload; raises `ProtocolError` naming the bad field."""
    return _parse(_ROBOT_ADAPTER, payload, "robot message")


def new_command(
    primitive_or_control: Primitive | Control,
    *,
    sender: str,
    seq: int,
    command_id: str,
    otp: Otp | None = None,
    ttl_s: float = MAX_COMMAND_AGE_S,
    now: float | None = None,
) -> Command:
    """A command stamped now, expiring `ttl_s` later."""
    issued = time.time() if now is None else now
    common = dict(command_id=command_id, sender=sender, seq=seq, issued_at=issued, expires_at=issued + ttl_s)
    if isinstance(primitive_or_control, Primitive):
        return PrimitiveCommand(primitive=primitive_or_control, otp=otp, **common)
    if otp is not None:
        raise ValueError("an OTP goes with a primitive, not with a control command")
    return ControlCommand(control=primitive_or_control, **common)


# ---------------------------------------------------------------- binary pose frames

POSE_MAGIC = b"HP"
# Header, little-endian: magic(2s) version(B) dtype(B) keypoints(H) values_per_keypoint(B)
# flags(B) seq(Q) stamp(d) t(d); then keypoints x values float32/float64, row-major.
POSE_HEADER = struct.Struct("<2sBBHBBQdd")
POSE_HEADER_SIZE = POSE_HEADER.size  # 32
POSE_DTYPE_CODES = {1: np.dtype("<f4"), 2: np.dtype("<f8")}
POSE_FLAG_DETECTED = 0x01  # a participant was detected; otherwise the values are zeros
POSE_VALUES = NUM_KEYPOINTS * VALUES_PER_KEYPOINT
POSE_FRAME_SIZES = {
    code: POSE_HEADER_SIZE + POSE_VALUES * dt.itemsize for code, dt in POSE_DTYPE_CODES.items()
}

assert POSE_HEADER_SIZE == 32


@dataclass(frozen=True)
class PoseFrame:
    """robot -> server on `pose_key`: the participant's 25 keypoints x (x, y, z, confidence).

    Binary, little-endian, 32-byte header then the values (see docs/PROTOCOL.md):
    offset 0 magic "HP", 2 version u8, 3 dtype u8 (1 float32, 2 float64),
    4 keypoints u16 (25), 6 values per keypoint u8 (4), 7 flags u8 (bit 0 detected),
    8 seq u64, 16 stamp f64 (robot wall clock), 24 t f64 (backend time), 32 values.
    """

    seq: int
    stamp: float
    t: float
    keypoints: np.ndarray  # (25, 4) float64 (float32 frames are widened on decode)
    detected: bool = True

    def to_bytes(self, dtype: Literal["float32", "float64"] = "float64") -> bytes:
        code = 1 if dtype == "float32" else 2
        values = np.asarray(self.keypoints, dtype=POSE_DTYPE_CODES[code])
        if values.shape != (NUM_KEYPOINTS, VALUES_PER_KEYPOINT):
            raise ValueError(f"pose keypoints have shape {values.shape}, expected (25, 4)")
        flags = POSE_FLAG_DETECTED if self.detected else 0
        header = POSE_HEADER.pack(
            POSE_MAGIC,
            PROTOCOL_VERSION,
            code,
            NUM_KEYPOINTS,
            VALUES_PER_KEYPOINT,
            flags,
            self.seq,
            self.stamp,
            self.t,
        )
        return header + values.tobytes(order="C")

    @classmethod
    def from_bytes(cls, payload: bytes) -> PoseFrame:
        if len(payload) < POSE_HEADER_SIZE:
            raise ProtocolError(
                f"pose frame: {len(payload)} bytes, shorter than the {POSE_HEADER_SIZE}-byte header",
                "pose: size",
            )
        magic, version, code, keypoints, per_kp, flags, seq, stamp, t = POSE_HEADER.unpack_from(payload)
        if magic != POSE_MAGIC:
            raise ProtocolError(f"pose frame: magic {magic!r}, expected {POSE_MAGIC!r}", "pose: magic")
        if version != PROTOCOL_VERSION:
            raise ProtocolError(
                f"pose frame: protocol version {version}, this side speaks {PROTOCOL_VERSION}",
                "pose: version",
            )
        if code not in POSE_DTYPE_CODES:
            raise ProtocolError(
                f"pose frame: dtype code {code}, expected 1 (float32) or 2 (float64)", "pose: dtype"
            )
        if (keypoints, per_kp) != (NUM_KEYPOINTS, VALUES_PER_KEYPOINT):
            raise ProtocolError(f"pose frame: {keypoints} x {per_kp} values, expected 25 x 4", "pose: shape")
        if len(payload) != POSE_FRAME_SIZES[code]:
            raise ProtocolError(
                f"pose frame: {len(payload)} bytes, expected {POSE_FRAME_SIZES[code]}", "pose: size"
            )
        if not (math.isfinite(stamp) and math.isfinite(t)):
            raise ProtocolError(f"pose frame: stamp {stamp} / t {t} must be finite", "pose: time")
        values = np.frombuffer(payload, POSE_DTYPE_CODES[code], offset=POSE_HEADER_SIZE)
        return cls(
            seq,
            stamp,
            t,
            values.astype(np.float64).reshape(NUM_KEYPOINTS, VALUES_PER_KEYPOINT),
            bool(flags & 1),
        )


# ---------------------------------------------------------------- binary camera frames

CAMERA_MAGIC = b"HC"
# Header, little-endian: magic(2s) version(B) encoding(B) width(H) height(H) name_len(B) 7 reserved
# bytes, seq(Q) stamp(d); then the camera name (UTF-8 ASCII, name_len bytes), then the compressed image.
CAMERA_HEADER = struct.Struct("<2sBBHHB7xQd")
CAMERA_HEADER_SIZE = CAMERA_HEADER.size  # 32
CAMERA_ENCODINGS = {1: "jpeg"}
CAMERA_MAX_BYTES = 2 * 1024 * 1024  # a frame larger than this is refused unread
CAMERA_NAME_MAX = 32
# Camera frames are a view for the wizard, never a safety input: publishers use congestion control DROP
# and the lowest priority, so a congested link drops frames before it delays pose, state or commands.

assert CAMERA_HEADER_SIZE == 32


def check_camera_name(camera: str) -> str:
    """A camera name is 1-32 characters of `[A-Za-z0-9_-]` (it is a key chunk and a URL path segment)."""
    if not (
        isinstance(camera, str)
        and 1 <= len(camera) <= CAMERA_NAME_MAX
        and all(ch.isascii() and (ch.isalnum() or ch in "-_") for ch in camera)
    ):
        raise ValueError(f"camera name {camera!r} must be 1-{CAMERA_NAME_MAX} characters of A-Z a-z 0-9 _ -")
    return camera


@dataclass(frozen=True)
class CameraFrame:
    """robot -> server on `camera_key`: one compressed image of one camera.

    Binary, little-endian, 32-byte header, the camera name, then the image bytes (see docs/PROTOCOL.md):
    offset 0 magic "HC", 2 version u8, 3 encoding u8 (1 JPEG), 4 width u16, 6 height u16,
    8 name length u8, 9-15 reserved (0), 16 seq u64, 24 stamp f64 (robot wall clock at capture), 32 name.
    """

    camera: str
    seq: int
    stamp: float
    width: int
    height: int
    data: bytes  # the compressed image
    encoding: Literal["jpeg"] = "jpeg"

    def to_bytes(self) -> bytes:
        name = check_camera_name(self.camera).encode()
        code = next(c for c, e in CAMERA_ENCODINGS.items() if e == self.encoding)
        header = CAMERA_HEADER.pack(
            CAMERA_MAGIC, PROTOCOL_VERSION, code, self.width, self.height, len(name), self.seq, self.stamp
        )
        return header + name + bytes(self.data)

    @classmethod
    def from_bytes(cls, payload: bytes) -> CameraFrame:
        def bad(text: str, reason: str) -> ProtocolError:
            return ProtocolError(f"camera frame: {text}", f"camera: {reason}")

        if len(payload) > CAMERA_MAX_BYTES:
            raise bad(f"{len(payload)} bytes exceeds {CAMERA_MAX_BYTES}", "too_large")
        if len(payload) < CAMERA_HEADER_SIZE:
            raise bad(f"{len(payload)} bytes, shorter than the {CAMERA_HEADER_SIZE}-byte header", "size")
        magic, version, code, width, height, name_len, seq, stamp = CAMERA_HEADER.unpack_from(payload)
        if magic != CAMERA_MAGIC:
            raise bad(f"magic {magic!r}, expected {CAMERA_MAGIC!r}", "magic")
        if version != PROTOCOL_VERSION:
            raise bad(f"protocol version {version}, this side speaks {PROTOCOL_VERSION}", "version")
        if code not in CAMERA_ENCODINGS:
            raise bad(f"encoding code {code}, expected 1 (JPEG)", "encoding")
        if not (0 < width and 0 < height):
            raise bad(f"size {width} x {height} must be positive", "shape")
        if not math.isfinite(stamp):
            raise bad(f"stamp {stamp} must be finite", "time")
        end = CAMERA_HEADER_SIZE + name_len
        try:
            camera = check_camera_name(payload[CAMERA_HEADER_SIZE:end].decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            raise bad(
                f"camera name {payload[CAMERA_HEADER_SIZE:end]!r} is not a valid name", "name"
            ) from None
        data = bytes(payload[end:])
        if not data.startswith(b"\xff\xd8"):  # the JPEG start-of-image marker
            raise bad(f"{len(data)} image bytes that do not start a JPEG (FF D8)", "not_jpeg")
        return cls(camera, seq, stamp, width, height, data, CAMERA_ENCODINGS[code])  # type: ignore[arg-type]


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
