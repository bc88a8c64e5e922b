"""REST: robots - modes, the control lease, commands, the policy's decision rule, live state."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, StrictBool

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.vocabulary import Primitive
from server.api_models.common import ManualControl, Mode, _Model
from server.api_models.proposals import ProposalView


class ModeIn(_Model):
    mode: Mode


class LeaseIn(_Model):
    take_over: StrictBool = False  # take the lease from its current holder (recorded); 0/1 are refused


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
    # timing classifier -> the confidence a "go" needs to propose (setting proposal_min_confidence, else the
    # bundle's recommended floor); `proposal_floor_from`: "setting", "bundle" or "none" (no floor recorded)
    proposal_floor: dict[str, float] = Field(default_factory=dict)
    proposal_floor_from: Literal["setting", "bundle", "none"] = "none"


class CommandView(_Model):
    command_id: str
    robot_id: str
    kind: Literal["primitive", "control"]
    name: str  # APPROACH, ..., HOLD, ESTOP, RESET
    otp: str | None
    issued_at: float
    acked: bool | None  # None until the robot's acknowledgement arrives
    ack_reason: str | None = None
    ack_detail: str = ""  # the robot's own words with a refusal (e.g. "REACH needs the base stationary")


class RobotStateView(_Model):
    """The last RobotState of a robot, as received (its fields by name: server.live_views.state_view)."""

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
    proposal: ProposalView | None  # the pending (or executing) proposal
    last_command: CommandView | None
    model_version: str | None = None  # the model version its policy runs (changes on a hot swap)
    armed: bool = False  # auto mode acts only while armed (POST .../arm), never by creating a session
    armed_at: float | None = None
    armed_by: str | None = None  # client id that armed it
    names: dict[str, str] = {}  # client id -> name given at login (lease holder, e-stop's client)
