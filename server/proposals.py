"""What one policy step proposes: the confidence of a "go" and the `ProposalView` it becomes (pure functions).

`LiveSession._propose` decides *whether* a step may propose (mode, latch, cooldown, arming, the confidence
floor); this module says *what* the proposal is and which floor applies (the setting, or the running
bundle's recommended one, so a hot swap brings its own), so the rules read in one place and are testable
alone.
"""

from __future__ import annotations

import uuid

from policy.bundle import PolicyBundle
from policy.fact_schema import Otp
from policy.proposal_floor import floor_at
from policy.vocabulary import NEEDS_OTP, PRIMITIVE_FOR_DECISION, TIMING_CLASSIFIER, DecisionPoint
from server.api_models import Mode, ProposalStatus, ProposalView
from server.settings import Settings


def proposal_floor(settings: Settings, bundle: PolicyBundle | None, point: DecisionPoint) -> float:
    """The confidence a "go" at `point` needs to propose: the setting `proposal_min_confidence` when it is
    a number, else the bundle's recommended floor for the point's timing classifier (0 without one)."""
    if settings.proposal_min_confidence is not None:
        return settings.proposal_min_confidence
    return floor_at(bundle.manifest.proposal_floor if bundle is not None else None, point)


def proposal_floors(settings: Settings, bundle: PolicyBundle | None) -> dict[str, float]:
    """The effective floor per timing classifier (what the policy view shows the operator)."""
    return {TIMING_CLASSIFIER[p]: proposal_floor(settings, bundle, p) for p in DecisionPoint}


def go_probability(step, point: DecisionPoint) -> float:
    """The timing classifier's "go" probability at `point` (a proposal's confidence)."""
    timing = step.outputs[TIMING_CLASSIFIER[point]]
    return float(timing.probabilities[timing.classes.index("go")])


def new_proposal(
    *,
    robot_id: str,
    session_id: int | None,
    point: DecisionPoint,
    step,
    confidence: float,
    mode: Mode,
    now: float,
    frame_stamp: float,
    settings: Settings,
) -> ProposalView:
    """The pending proposal for a "go" at `point`: its primitive, the OTP (MIDDLE when the classifier gave
    none), and the deadline of its mode (assist: expiry; auto: the end of the grace period)."""
    primitive = PRIMITIVE_FOR_DECISION[point]
    otp = (Otp(step.otp) if step.otp else Otp.MIDDLE) if primitive in NEEDS_OTP else None
    return ProposalView(
        id=uuid.uuid4().hex,
        robot_id=robot_id,
        session_id=session_id,
        decision_point=point,
        primitive=primitive,
        otp=otp,
        confidence=confidence,
        probabilities={o.classifier: list(o.probabilities) for o in step.outputs.values()},
        model_version=step.model_version,
        mode=mode,
        created_at=now,
        expires_at=now + settings.proposal_expiry_s if mode == Mode.ASSIST else None,
        execute_at=now + settings.grace_period_s if mode == Mode.AUTO else None,
        status=ProposalStatus.PENDING,
        resolved_at=None,
        frame_stamp=frame_stamp,
    )
