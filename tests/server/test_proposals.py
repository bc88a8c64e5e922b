"""server/proposals.py: a policy step's "go" confidence and the proposal it becomes (pure functions)."""

from __future__ import annotations

from types import SimpleNamespace

from policy.fact_schema import Otp
from policy.vocabulary import TIMING_CLASSIFIER, DecisionPoint, Primitive
from server.api_models import Mode, ProposalStatus
from server.proposals import go_probability, new_proposal
from server.settings import Settings


def _output(name: str, classes: tuple[str, ...], probabilities: tuple[float, ...]):
    return SimpleNamespace(classifier=name, classes=classes, probabilities=probabilities)


def _step(point: DecisionPoint, go: float, otp: str | None):
    timing = TIMING_CLASSIFIER[point]
    outputs = {timing: _output(timing, ("wait", "go"), (1 - go, go))}
    if otp is not None:
        outputs["otp"] = _output("otp", ("LEFT", "MIDDLE", "RIGHT"), (0.2, 0.3, 0.5))
    return SimpleNamespace(outputs=outputs, otp=otp, model_version="hc-test")


def _proposal(point: DecisionPoint, otp: str | None, mode: Mode):
    step = _step(point, 0.75, otp)
    settings = Settings(proposal_expiry_s=8.0, grace_period_s=2.0)
    return new_proposal(
        robot_id="fetch1",
        session_id=3,
        point=point,
        step=step,
        confidence=go_probability(step, point),
        mode=mode,
        now=100.0,
        frame_stamp=99.9,
        settings=settings,
    )


def test_go_probability_is_the_timing_classifiers_go_column():
    step = _step(DecisionPoint.START_EPISODE, 0.75, None)
    assert go_probability(step, DecisionPoint.START_EPISODE) == 0.75


def test_a_proposal_takes_the_points_primitive_and_the_classifiers_otp():
    p = _proposal(DecisionPoint.START_TRANSFER, "RIGHT", Mode.ASSIST)
    assert p.primitive == Primitive.REACH and p.otp == Otp.RIGHT and p.confidence == 0.75
    assert p.status == ProposalStatus.PENDING and p.probabilities["otp"] == [0.2, 0.3, 0.5]
    assert (p.expires_at, p.execute_at) == (108.0, None)  # assist: the operator's deadline


def test_an_otp_primitive_without_an_otp_is_middle_and_auto_waits_the_grace_period():
    p = _proposal(DecisionPoint.START_TRANSFER, None, Mode.AUTO)
    assert p.otp == Otp.MIDDLE and (p.expires_at, p.execute_at) == (None, 102.0)


def test_approach_carries_an_otp_and_retract_none():
    assert _proposal(DecisionPoint.START_EPISODE, "LEFT", Mode.ASSIST).primitive == Primitive.APPROACH
    assert _proposal(DecisionPoint.START_EPISODE, "LEFT", Mode.ASSIST).otp == Otp.LEFT
    assert _proposal(DecisionPoint.TRANSFER_COMPLETE, "LEFT", Mode.ASSIST).otp is None
