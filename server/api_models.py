"""Every REST body and WebSocket message of the console's API: the single source (docs/API.md).

REST: request bodies end in `In`/`Body`, responses are `...View`. WebSocket: the
server sends `ServerMessage`s (each with a `type` literal, a per-connection
`seq` and the server's wall-clock `server_time`, so a page can show data age and
spot gaps); a client sends `ClientMessage`s. Both are discriminated unions on
`type`. Enum texts match the study record (migrations/m001) and FACT.
"""

from __future__ import annotations

from enum import Enum
from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from robot_bridge.primitives import DecisionPoint, Primitive

API_VERSION = 1


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


# ---------------------------------------------------------------- enums


class Role(str, Enum):
    OPERATOR = "operator"  # commands robots (with the lease), e-stops, runs sessions
    OBSERVER = "observer"  # labels episodes
    VIEWER = "viewer"  # read-only


class Mode(str, Enum):
    TELEOP = "teleop"  # operator commands every primitive; predictions are hints
    ASSIST = "assist"  # proposals wait for approval; expire after `proposal_expiry_s`
    AUTO = "auto"  # proposals execute after `grace_period_s` unless vetoed


class Condition(str, Enum):
    TELEOP = "teleop"
    ASSIST = "assist"
    AUTO = "auto"


class StageName(str, Enum):
    PREPARATION = "Preparation"
    ASSEMBLY = "Assembly"
    PAINTING = "Painting"
    QUESTIONNAIRE = "Questionnaire"  # the pause for questionnaires (kind "pause")


class ProposalStatus(str, Enum):
    PENDING = "pending"
    APPROVED = "approved"  # by the operator (maybe with another OTP) or by the grace period in auto
    REJECTED = "rejected"  # "not now"
    VETOED = "vetoed"  # auto mode, operator stopped it (before or while it ran)
    EXPIRED = "expired"
    SUPERSEDED = "superseded"  # the robot moved on (phase changed, manual command, mode switch, robot lost)
    EXECUTED = "executed"  # approved and the robot finished the primitive


class Quality(str, Enum):
    GOOD = "GOOD"
    BAD = "BAD"
    NEUTRAL = "NEUTRAL"


class HandoverTypeLabel(str, Enum):
    ROBOT_TO_HUMAN = "ROBOT TO HUMAN"
    HUMAN_TO_ROBOT = "HUMAN TO ROBOT"
    BOTH = "BOTH"  # bidirectional


class ErrorCategory(str, Enum):
    TIMING_EARLY = "timing_early"
    TIMING_LATE = "timing_late"
    WRONG_LOCATION = "wrong_location"
    NO_REACTION = "no_reaction"  # the primitive could not react
    OTHER = "other"


ManualControl = Literal["HOLD", "RESUME", "REVERSE"]


# ---------------------------------------------------------------- REST: health, auth, config


class ErrorView(_Model):
    detail: str  # what was wrong (401 token, 403 role, 404 unknown id, 409 not possible now)


class RobotHealth(_Model):
    robot_id: str
    alive: bool  # liveliness token present
    last_state_age_s: float | None  # seconds since the last RobotState arrived


class HealthView(_Model):
    status: Literal["ok"] = "ok"
    server_version: str
    api_version: int = API_VERSION
    schema_version: int
    protocol_version: int
    robots: list[RobotHealth]


class MeView(_Model):
    role: Role


class ConfigView(_Model):
    """What a page needs to draw controls: timings, thresholds, the 3D scene."""

    grace_period_s: float
    proposal_expiry_s: float
    max_prediction_age_s: float
    thresholds: dict[str, list[float]]  # classifier -> per-class thresholds
    vote_window_s: float
    scene_url: str | None  # viser page to embed, if the scene runs
    model_version: str | None


# ---------------------------------------------------------------- REST: participants, sessions, stages


class ParticipantIn(_Model):
    code: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")
    notes: str = Field("", max_length=2000)


class ParticipantView(_Model):
    id: int
    code: str
    notes: str
    created_at: float


class SessionIn(_Model):
    participant_code: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")  # created if new
    condition: Condition
    robot_id: str = Field(min_length=1, max_length=64)
    notes: str = Field("", max_length=2000)


class StageView(_Model):
    name: str
    kind: Literal["task", "pause"]
    start_time_s: float
    end_time_s: float | None


class SessionView(_Model):
    id: int
    participant_code: str | None
    condition: str  # teleop / assist / auto, or "imported"
    robot_id: str
    model_version: str | None
    source: Literal["live", "import"]
    started_at: float
    ended_at: float | None
    stages: list[StageView]
    current_stage: StageView | None


class StageIn(_Model):
    name: StageName


# ---------------------------------------------------------------- REST: robots, modes, lease, commands


class ModeIn(_Model):
    mode: Mode


class LeaseIn(_Model):
    take_over: bool = False  # take the lease from its current holder (recorded)


class LeaseView(_Model):
    holder: str | None  # client id
    since: float | None
    previous_holder: str | None = None


class ControlIn(_Model):
    control: ManualControl


class ManualPrimitiveIn(_Model):
    primitive: Primitive
    otp: Otp | None = None  # required by APPROACH and REACH (MIDDLE if omitted)


class PolicySettingsIn(_Model):
    """Change the robot's decision rule live (recorded); omitted fields stay as they are."""

    thresholds: dict[str, list[float]] | None = None  # classifier -> per-class thresholds in [0, 1]
    vote_window_s: float | None = Field(None, gt=0, le=10)


class PolicyView(_Model):
    robot_id: str
    model_version: str | None
    thresholds: dict[str, list[float]]
    vote_window_s: float


class CommandView(_Model):
    command_id: str
    robot_id: str
    kind: Literal["primitive", "control"]
    name: str  # APPROACH, ..., HOLD, ESTOP, RESET
    otp: str | None
    issued_at: float
    acked: bool | None  # None until the robot's acknowledgement arrives
    ack_reason: str | None = None


class RobotStateView(_Model):
    """The last RobotState of a robot, as received (robot_bridge.protocol.RobotState)."""

    seq: int
    stamp: float  # robot clock
    received_at: float  # server clock
    t: float
    episode: int
    status: Status | None
    arm_status: ArmStatus | None
    base_status: BaseStatus | None
    otp: Otp | None
    base_x: float
    base_y: float
    base_theta: float
    gripper: list[float]  # x y z qx qy qz qw
    handover_goal: list[float]
    primitive: Primitive | None
    progress: float
    held: bool
    hold_reason: str | None
    estopped: bool


class EstopView(_Model):
    latched: bool  # the server refuses every command but RESET
    robot_confirmed: bool  # the robot's ack of ESTOP (or its state) says it is stopped
    requested_at: float | None
    confirmed_at: float | None
    by: str | None  # client id


class RobotView(_Model):
    robot_id: str
    alive: bool
    mode: Mode
    lease: LeaseView
    estop: EstopView
    session_id: int | None  # the active session recording this robot
    state: RobotStateView | None
    proposal: "ProposalView | None"  # the pending (or executing) proposal
    last_command: CommandView | None


# ---------------------------------------------------------------- predictions, proposals, decisions


class ClassifierView(_Model):
    name: str  # episode_start, transfer_start, transfer_complete, otp
    classes: list[str]
    probabilities: list[float]
    thresholds: list[float]
    decision: str | None  # the class chosen by the rule (majority over the vote window)


class PredictionView(_Model):
    robot_id: str
    decision_point: DecisionPoint | None
    model_version: str
    frame_seq: int
    frame_stamp: float  # robot clock of the pose frame
    classifiers: list[ClassifierView]
    otp_probabilities: dict[str, float] | None  # LEFT/MIDDLE/RIGHT, when the OTP classifier ran


class ProposalView(_Model):
    id: str
    robot_id: str
    session_id: int | None
    decision_point: DecisionPoint
    primitive: Primitive
    otp: Otp | None
    confidence: float
    probabilities: dict[str, list[float]]  # classifier -> class probabilities behind it
    model_version: str | None
    mode: Mode
    created_at: float
    expires_at: float | None  # assist: expires unresolved at this time
    execute_at: float | None  # auto: executes at this time unless vetoed
    status: ProposalStatus
    resolved_at: float | None
    frame_stamp: float | None = None  # robot clock of the pose frame that triggered it (data age, latency)


class ApproveIn(_Model):
    otp: Otp | None = None  # change the OTP and approve


class DecisionView(_Model):
    id: int
    session_id: int | None
    proposal_id: str | None
    created_at: float
    actor: str
    action: str  # approve, change_otp, reject, veto, hold, resume, reverse, manual, estop, reset, auto_execute, expire
    proposed_primitive: str | None
    proposed_otp: str | None
    executed_primitive: str | None
    executed_otp: str | None
    reaction_time_s: float | None


class ActionResult(_Model):
    ok: bool = True
    decision_id: int | None = None
    command_id: str | None = None
    detail: str = ""


# ---------------------------------------------------------------- episodes, annotations, models


class AnnotationIn(_Model):
    """One observer click: fields given replace those of the latest revision; a new revision is stored."""

    quality: Quality | None = None
    handover_type: HandoverTypeLabel | None = None
    errors: list[ErrorCategory] | None = None
    notes: str | None = Field(None, max_length=4000)
    notes_time_s: float | None = Field(None, ge=0, le=1e6)  # session time the note refers to


class AnnotationView(_Model):
    id: int
    session_id: int
    episode: int
    revision: int
    quality: Quality | None
    handover_type: HandoverTypeLabel | None
    errors: list[ErrorCategory]
    notes: str
    notes_time_s: float | None
    author: str
    created_at: float


class EpisodeView(_Model):
    session_id: int
    number: int
    start_time_s: float
    end_time_s: float | None  # None while running
    handover_type: str | None
    otp: str | None
    length_s: float | None
    pause_work_s: float | None
    pause_storage_s: float | None
    annotation: AnnotationView | None  # latest revision


class ModelView(_Model):
    version: str
    parent: str | None
    path: str
    fingerprint: str
    created_at: float
    in_use: bool


# ---------------------------------------------------------------- WebSocket: server -> client


class _ServerMsg(_Model):
    seq: int = 0  # per connection, +1 each message
    server_time: float = 0.0  # server wall clock when sent


class SnapshotMsg(_ServerMsg):
    """First message after (re)connecting: everything a page needs to draw itself."""

    type: Literal["snapshot"] = "snapshot"
    role: Role
    client_id: str
    config: ConfigView
    robots: list[RobotView]
    sessions: list[SessionView]  # active (not ended) sessions
    episodes: list[EpisodeView]  # of the active sessions
    annotations: list[AnnotationView]  # latest revisions, active sessions


class RobotMsg(_ServerMsg):
    """A robot's mode, lease, e-stop, liveliness or proposal changed."""

    type: Literal["robot"] = "robot"
    robot: RobotView


class RobotStateMsg(_ServerMsg):
    type: Literal["robot_state"] = "robot_state"
    robot_id: str
    state: RobotStateView


class PoseMsg(_ServerMsg):
    type: Literal["pose"] = "pose"
    robot_id: str
    frame_seq: int
    stamp: float  # robot clock
    keypoints: list[list[float]]  # 25 x (x, y, z, confidence)
    detected: bool


class PredictionMsg(_ServerMsg):
    type: Literal["prediction"] = "prediction"
    prediction: PredictionView


class ProposalMsg(_ServerMsg):
    """A proposal was created or changed status."""

    type: Literal["proposal"] = "proposal"
    proposal: ProposalView


class DecisionMsg(_ServerMsg):
    type: Literal["decision"] = "decision"
    decision: DecisionView


class CommandMsg(_ServerMsg):
    """A command was sent, or its acknowledgement arrived."""

    type: Literal["command"] = "command"
    command: CommandView


class EpisodeMsg(_ServerMsg):
    type: Literal["episode"] = "episode"
    episode: EpisodeView


class AnnotationMsg(_ServerMsg):
    type: Literal["annotation"] = "annotation"
    annotation: AnnotationView


class SessionMsg(_ServerMsg):
    type: Literal["session"] = "session"
    session: SessionView


class PongMsg(_ServerMsg):
    type: Literal["pong"] = "pong"
    id: int
    client_time: float  # echoed from the ping: round trip = now - client_time


class ResultMsg(_ServerMsg):
    """Reply to a client action message with a `request_id`."""

    type: Literal["result"] = "result"
    request_id: str | None
    ok: bool
    status: int = 200  # the HTTP status the same action gets over REST
    detail: str = ""
    decision_id: int | None = None
    command_id: str | None = None


ServerMessage = Annotated[
    Union[
        SnapshotMsg, RobotMsg, RobotStateMsg, PoseMsg, PredictionMsg, ProposalMsg, DecisionMsg,
        CommandMsg, EpisodeMsg, AnnotationMsg, SessionMsg, PongMsg, ResultMsg,
    ],
    Field(discriminator="type"),
]  # fmt: skip


# ---------------------------------------------------------------- WebSocket: client -> server


class _ClientMsg(_Model):
    request_id: str | None = Field(None, max_length=64)  # echoed in the ResultMsg


class PingMsg(_ClientMsg):
    type: Literal["ping"] = "ping"
    id: int
    client_time: float


class ApproveMsg(_ClientMsg):
    type: Literal["approve"] = "approve"
    proposal_id: str
    otp: Otp | None = None


class RejectMsg(_ClientMsg):
    type: Literal["reject"] = "reject"
    proposal_id: str


class VetoMsg(_ClientMsg):
    type: Literal["veto"] = "veto"
    robot_id: str


class ControlMsg(_ClientMsg):
    type: Literal["control"] = "control"
    robot_id: str
    control: ManualControl


class ManualMsg(_ClientMsg):
    type: Literal["manual"] = "manual"
    robot_id: str
    primitive: Primitive
    otp: Otp | None = None


class EstopMsg(_ClientMsg):
    type: Literal["estop"] = "estop"
    robot_id: str


class EstopResetMsg(_ClientMsg):
    type: Literal["estop_reset"] = "estop_reset"
    robot_id: str


class SetModeMsg(_ClientMsg):
    type: Literal["set_mode"] = "set_mode"
    robot_id: str
    mode: Mode


class LeaseMsg(_ClientMsg):
    type: Literal["lease"] = "lease"
    robot_id: str
    take_over: bool = False


class AnnotateMsg(_ClientMsg):
    type: Literal["annotate"] = "annotate"
    session_id: int = Field(ge=1, le=2**53)
    episode: int = Field(ge=0, le=10**6)
    update: AnnotationIn


ClientMessage = Annotated[
    Union[
        PingMsg, ApproveMsg, RejectMsg, VetoMsg, ControlMsg, ManualMsg, EstopMsg, EstopResetMsg,
        SetModeMsg, LeaseMsg, AnnotateMsg,
    ],
    Field(discriminator="type"),
]  # fmt: skip

CLIENT_ADAPTER: TypeAdapter = TypeAdapter(ClientMessage)
SERVER_ADAPTER: TypeAdapter = TypeAdapter(ServerMessage)

# Client messages and the role each needs (checked on every message).
CLIENT_MESSAGE_ROLES: dict[str, tuple[Role, ...]] = {
    "ping": (Role.OPERATOR, Role.OBSERVER, Role.VIEWER),
    "annotate": (Role.OBSERVER, Role.OPERATOR),
    **{t: (Role.OPERATOR,) for t in (
        "approve", "reject", "veto", "control", "manual", "estop", "estop_reset", "set_mode", "lease")},
}  # fmt: skip

RobotView.model_rebuild()
