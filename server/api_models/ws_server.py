"""WebSocket, server -> client: every `ServerMessage` (a `type` literal, a per-connection `seq`, `server_time`)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, TypeAdapter

from server.api_models.common import Role, _Model
from server.api_models.health import ConfigView
from server.api_models.proposals import DecisionView, PredictionView, ProposalView
from server.api_models.robots import CommandView, RobotStateView, RobotView
from server.api_models.study import AnnotationView, EpisodeView, SessionView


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
    SnapshotMsg
    | RobotMsg
    | RobotStateMsg
    | PoseMsg
    | PredictionMsg
    | ProposalMsg
    | DecisionMsg
    | CommandMsg
    | EpisodeMsg
    | AnnotationMsg
    | SessionMsg
    | PongMsg
    | ResultMsg,
    Field(discriminator="type"),
]


SERVER_ADAPTER: TypeAdapter = TypeAdapter(ServerMessage)
