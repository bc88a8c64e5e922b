"""API views built from live data (pure functions): robot state, predictions, decisions."""

from __future__ import annotations

from policy.fact_schema import Otp
from policy.vocabulary import OTP_CLASSIFIER, DecisionPoint
from robot_bridge.protocol import PoseFrame, RobotState
from server import live_record as rec
from server.api_models import ClassifierView, DecisionView, PredictionView, ProposalView, RobotStateView

_STATE_FIELDS = set(RobotStateView.model_fields) - {
    "received_at"
}  # the view shows these of the wire's RobotState


def state_view(s: RobotState | None, received_at: float | None) -> RobotStateView | None:
    if s is None:
        return None
    return RobotStateView.model_validate(
        {**s.model_dump(mode="json", include=_STATE_FIELDS), "received_at": received_at or 0.0}
    )


def prediction_view(robot_id: str, point: DecisionPoint | None, step, frame: PoseFrame) -> PredictionView:
    """From a policy.runner.PolicyStep."""
    classifiers = [
        ClassifierView(
            name=o.classifier,
            classes=list(o.classes),
            probabilities=list(o.probabilities),
            thresholds=list(o.thresholds),
            decision=o.decision,
        )
        for o in step.outputs.values()
    ]
    otp_out = step.outputs.get(OTP_CLASSIFIER)
    return PredictionView(
        robot_id=robot_id,
        decision_point=point,
        model_version=step.model_version,
        frame_seq=frame.seq,
        frame_stamp=frame.stamp,
        classifiers=classifiers,
        otp_probabilities=dict(zip(otp_out.classes, otp_out.probabilities)) if otp_out else None,
    )


def decision_view(d: rec.DecisionRow, decision_id: int | None, created_at: float) -> DecisionView:
    return DecisionView(
        id=decision_id or 0,
        session_id=d.session_id,
        proposal_id=d.proposal_id,
        created_at=created_at,
        actor=d.actor,
        person=(d.details or {}).get("person"),
        mode=(d.details or {}).get("mode"),
        action=d.action,
        proposed_primitive=d.proposed_primitive,
        proposed_otp=d.proposed_otp,
        executed_primitive=d.executed_primitive,
        executed_otp=d.executed_otp,
        reaction_time_s=d.reaction_time_s,
    )


def proposal_otp_probability(p: ProposalView, prediction: PredictionView | None) -> float | None:
    """The OTP classifier's probability of a proposal's OTP in the proposal's own frame (the 3D label's
    figure), or None when the proposal carries no OTP probabilities."""
    probabilities = (p.probabilities or {}).get(OTP_CLASSIFIER)
    shown = prediction.classifiers if prediction is not None else []
    classes = next((list(c.classes) for c in shown if c.name == OTP_CLASSIFIER), [o.value for o in Otp])
    i = classes.index(p.otp.value) if p.otp is not None and p.otp.value in classes else -1
    return probabilities[i] if probabilities and 0 <= i < len(probabilities) else None
