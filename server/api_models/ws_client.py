"""WebSocket, client -> server: every `ClientMessage` and the role each needs."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, TypeAdapter

from policy.fact_schema import Otp
from policy.vocabulary import Primitive
from server.api_models.common import ManualControl, Mode, Role, _Model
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
    PingMsg | ApproveMsg | RejectMsg | VetoMsg | ControlMsg | ManualMsg | EstopMsg | EstopResetMsg | SetModeMsg | ArmMsg | LeaseMsg | AnnotateMsg,
    Field(discriminator="type"),
]  # fmt: skip

CLIENT_ADAPTER: TypeAdapter = TypeAdapter(ClientMessage)

# Client messages and the role each needs (checked on every message).
CLIENT_MESSAGE_ROLES: dict[str, tuple[Role, ...]] = {
    "ping": (Role.OPERATOR, Role.OBSERVER, Role.VIEWER),
    "annotate": (Role.OBSERVER, Role.OPERATOR),
    **{t: (Role.OPERATOR,) for t in (
        "approve", "reject", "veto", "control", "manual", "estop", "estop_reset", "set_mode", "arm", "lease")},
}  # fmt: skip
