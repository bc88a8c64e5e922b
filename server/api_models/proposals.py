"""Predictions, proposals and the operator's decisions on them."""

from __future__ import annotations

from policy.fact_schema import Otp
from policy.vocabulary import DecisionPoint, Primitive
from server.api_models.common import Mode, ProposalStatus, _Model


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
    actor: str  # operator client id, "policy" (auto mode) or "server" (expiry)
    person: str | None = None  # the name the operator gave at login
    mode: str | None = None  # teleop, assist or auto: the mode in force
    action: str  # approve, change_otp, reject, veto, hold, resume, reverse, manual, estop, reset, auto_execute, expire
    proposed_primitive: str | None
    proposed_otp: str | None
    executed_primitive: str | None
    executed_otp: str | None
    reaction_time_s: float | None
