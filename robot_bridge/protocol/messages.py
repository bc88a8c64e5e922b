"""The JSON messages of the robot link: pydantic v2 models (frozen, extra fields forbidden, a `type` literal),
the two discriminated unions and their strict parsers, and `new_command`.
"""

from __future__ import annotations

import time
from enum import Enum
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.vocabulary import Control, Primitive
from robot_bridge.lab import Pose7
from robot_bridge.protocol.base import MAX_COMMAND_AGE_S, ProtocolError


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


class JsonMessage(BaseModel):
    """The base of every JSON message."""

    # Strict on the wire (see `_parse`): no "5" for an int, no 1 for a bool; and never Infinity or NaN.
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    def to_bytes(self) -> bytes:
        return self.model_dump_json().encode()


class RobotState(JsonMessage):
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


class PrimitiveCommand(JsonMessage):
    """server -> robot on `command_key`: start a primitive (with an OTP for APPROACH / REACH)."""

    type: Literal["primitive"] = "primitive"
    command_id: str = Field(min_length=1, max_length=64)
    sender: str = Field(min_length=1, max_length=64)  # server id; `seq` is ordered per sender
    seq: int = Field(ge=0)
    issued_at: float  # sender wall clock, s since the Unix epoch
    expires_at: float
    primitive: Primitive
    otp: Otp | None = None


class ControlCommand(JsonMessage):
    """server -> robot on `command_key`: HOLD, RESUME, REVERSE, ESTOP or RESET."""

    type: Literal["control"] = "control"
    command_id: str = Field(min_length=1, max_length=64)
    sender: str = Field(min_length=1, max_length=64)
    seq: int = Field(ge=0)
    issued_at: float
    expires_at: float
    control: Control


class Heartbeat(JsonMessage):
    """server -> robot on `heartbeat_key`, every ~0.1 s: the server is alive and announces its version."""

    type: Literal["heartbeat"] = "heartbeat"
    sender: str = Field(min_length=1, max_length=64)
    seq: int = Field(ge=0)
    sent_at: float
    protocol_version: int


class CommandAck(JsonMessage):
    """robot -> server on `ack_key`: whether a command was accepted, and why not."""

    type: Literal["ack"] = "ack"
    robot_id: str
    command_id: str
    seq: int
    accepted: bool
    reason: RefusalReason | None = None
    detail: str = ""
    received_at: float


class ProgressEvent(JsonMessage):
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


class BridgeCounters(JsonMessage):
    """What the bridge has seen since it started (part of `RobotInfo`)."""

    type: Literal["bridge_counters"] = "bridge_counters"
    malformed: int = 0
    accepted: int = 0
    refused: int = 0
    heartbeats: int = 0
    heartbeats_ignored: int = 0  # valid heartbeats from a sender that holds no live controller token
    pose_frames: int = 0


class RobotInfo(JsonMessage):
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


ServerToRobot = Annotated[PrimitiveCommand | ControlCommand | Heartbeat, Field(discriminator="type")]
RobotToServer = Annotated[RobotState | CommandAck | ProgressEvent | RobotInfo, Field(discriminator="type")]
Command = PrimitiveCommand | ControlCommand

SERVER_TO_ROBOT: TypeAdapter[ServerToRobot] = TypeAdapter(ServerToRobot)
ROBOT_TO_SERVER: TypeAdapter[RobotToServer] = TypeAdapter(RobotToServer)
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
    return _parse(SERVER_TO_ROBOT, payload, "server message")


def parse_robot_message(payload: bytes | str) -> RobotState | CommandAck | ProgressEvent | RobotInfo:
    """Decode a robot -> server JSON payload; raises `ProtocolError` naming the bad field."""
    return _parse(ROBOT_TO_SERVER, payload, "robot message")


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
