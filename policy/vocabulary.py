"""The study's action vocabulary, defined once: primitives, controls, decision points, their tables,
the operator's decision actions and the 0.1 s time step.

It lives at the bottom of the import graph (policy/ imports nothing else of ours) so that the policy,
the robot link, the simulator and the server all import the same definitions: `robot_bridge/` may
import `policy/`, never the other way round. The FACT file format stays in `policy.fact_schema` and
the keypoint layout in `policy.keypoints`; this module holds what is not a file format but the
published system's way of splitting an episode (../shared/DESIGN.md "Action primitives and decision
points"). The enums are `str` enums: a member equals its text, so dicts keyed by them also answer
the text (a `decision_point` column, a JSON field).
"""

from __future__ import annotations

from enum import Enum

STEP_S = 0.1  # one FACT row, one policy step: the 10 Hz of the published logs


class Primitive(str, Enum):
    """The robot's action primitives (AP1-AP4 of the published policy)."""

    APPROACH = "APPROACH"  # AP1: drive from the storage desk to the participant
    REACH = "REACH"  # AP2: extend the arm to the object transfer position (OTP)
    RETRACT = "RETRACT"  # AP3: tuck, rotate, drive back to the storage desk, rotate back
    STORAGE_EXCHANGE = "STORAGE_EXCHANGE"  # AP4: exchange with the experimenter (not learned)


class Control(str, Enum):
    """Commands that act on the running primitive or the robot as a whole."""

    HOLD = "HOLD"
    RESUME = "RESUME"
    REVERSE = "REVERSE"
    ESTOP = "ESTOP"
    RESET = "RESET"  # clears a latched e-stop


class DecisionPoint(str, Enum):
    """Where the policy decides; each proposes one primitive."""

    START_EPISODE = "START_EPISODE"  # at storage: go to the participant? -> APPROACH (+ OTP)
    START_TRANSFER = "START_TRANSFER"  # at the participant: reach now? -> REACH (+ OTP)
    TRANSFER_COMPLETE = "TRANSFER_COMPLETE"  # holding at the OTP: done? -> RETRACT


class DecisionAction(str, Enum):
    """What a row of the `decisions` table records (its `action` column; migration 008 CHECKs it)."""

    APPROVE = "approve"  # the operator accepted the proposal as it was
    CHANGE_OTP = "change_otp"  # ... with another OTP
    REJECT = "reject"  # "not now" (assist)
    VETO = "veto"  # stopped the policy: a pending proposal cancelled, a running one held
    EXPIRE = "expire"  # the server: an assist proposal nobody answered in time
    MANUAL = "manual"  # the operator commanded a primitive (Wizard-of-Oz)
    HOLD = "hold"
    RESUME = "resume"
    REVERSE = "reverse"
    ESTOP = "estop"
    RESET = "reset"  # the e-stop reset
    AUTO_EXECUTE = "auto_execute"  # the policy: an auto proposal ran after its grace period
    AUTO_SKIPPED = "auto_skipped"  # the policy: an auto proposal could not run (superseded)

    @classmethod
    def of_control(cls, control: Control) -> DecisionAction:
        """The action recorded for an operator's HOLD / RESUME / REVERSE / ESTOP / RESET."""
        return cls(control.value.lower())


PRIMITIVE_FOR_DECISION: dict[DecisionPoint, Primitive] = {
    DecisionPoint.START_EPISODE: Primitive.APPROACH,
    DecisionPoint.START_TRANSFER: Primitive.REACH,
    DecisionPoint.TRANSFER_COMPLETE: Primitive.RETRACT,
}
DECISION_FOR_PRIMITIVE: dict[Primitive, DecisionPoint] = {p: d for d, p in PRIMITIVE_FOR_DECISION.items()}
NEEDS_OTP: tuple[Primitive, ...] = (Primitive.APPROACH, Primitive.REACH)  # primitives that go to an OTP

OTP_CLASSIFIER = "otp"
# The binary ("go" / "wait") classifier that answers each decision point.
TIMING_CLASSIFIER: dict[DecisionPoint, str] = {
    DecisionPoint.START_EPISODE: "episode_start",
    DecisionPoint.START_TRANSFER: "transfer_start",
    DecisionPoint.TRANSFER_COMPLETE: "transfer_complete",
}
# Every classifier evaluated at a decision point: its timing classifier, and the OTP classifier where
# the proposed primitive goes to an OTP.
CLASSIFIERS_AT: dict[DecisionPoint, tuple[str, ...]] = {
    point: (timing, OTP_CLASSIFIER) if PRIMITIVE_FOR_DECISION[point] in NEEDS_OTP else (timing,)
    for point, timing in TIMING_CLASSIFIER.items()
}
