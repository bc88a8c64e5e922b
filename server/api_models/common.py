"""Shared by every API model: the strict base class, the enums (texts as in the study record and FACT), errors."""

from __future__ import annotations

from enum import Enum
from typing import Literal

from pydantic import BaseModel, ConfigDict

API_VERSION = 1


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


# ---------------------------------------------------------------- enums


class Role(str, Enum):
    OPERATOR = "operator"  # commands robots (with the lease), e-stops, runs sessions
    OBSERVER = "observer"  # labels episodes
    VIEWER = "viewer"  # read-only
    PARTICIPANT = "participant"  # the questionnaire tablet: reads the open questionnaire, submits answers


class Mode(str, Enum):
    """The autonomy mode of a robot, and a session's condition (`SessionIn.condition`)."""

    TELEOP = "teleop"  # operator commands every primitive; predictions are hints
    ASSIST = "assist"  # proposals wait for approval; expire after `proposal_expiry_s`
    AUTO = "auto"  # proposals execute after `grace_period_s` unless vetoed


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


class ErrorCategory(str, Enum):
    TIMING_EARLY = "timing_early"
    TIMING_LATE = "timing_late"
    WRONG_LOCATION = "wrong_location"
    NO_REACTION = "no_reaction"  # the primitive could not react
    OTHER = "other"


ManualControl = Literal["HOLD", "RESUME", "REVERSE"]


# ---------------------------------------------------------------- errors and action results


class ErrorView(_Model):
    detail: str  # what was wrong (401 token, 403 role, 404 unknown id, 409 not possible now, 422 a rule)


class ValidationIssue(BaseModel):
    loc: list[str | int]
    msg: str
    type: str
    input: object = None
    ctx: dict | None = None


class ValidationErrorView(BaseModel):
    detail: list[ValidationIssue]  # 422 from request validation: one entry per problem


# A 422 is either request validation (a list) or a rule that refused the values (one sentence).
UNPROCESSABLE = {422: {"model": ValidationErrorView | ErrorView, "description": "invalid request or values"}}


class ActionResult(_Model):
    ok: bool = True
    decision_id: int | None = None
    command_id: str | None = None
    detail: str = ""
