"""WebSocket, client -> server: every `ClientMessage` (the roles each action needs: server.actions.ACTION_ROLES)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, TypeAdapter

from policy.fact_schema import Otp
from policy.vocabulary import Primitive
from server.api_models.common import ManualControl, Mode, _Model
from server.api_models.study import AnnotationIn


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


class ArmMsg(_ClientMsg):
    """Arm (or with `armed: false` disarm) auto mode, as POST / DELETE /api/robots/{id}/arm."""

    type: Literal["arm"] = "arm"
    robot_id: str
    armed: bool = True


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
    PingMsg
    | ApproveMsg
    | RejectMsg
    | VetoMsg
    | ControlMsg
    | ManualMsg
    | EstopMsg
    | EstopResetMsg
    | SetModeMsg
    | ArmMsg
    | LeaseMsg
    | AnnotateMsg,
    Field(discriminator="type"),
]

CLIENT_ADAPTER: TypeAdapter = TypeAdapter(ClientMessage)
