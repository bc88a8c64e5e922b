"""The simulated assist operator: answers proposals like a person at the console.

After a human reaction time it approves (with another OTP when it believes
another side), or says "not now" when it sees no cue; a cue counts once it has
been visible `cue_perception_s`. When the participant has been signalling for
`manual_after_s` with no proposal, it commands the primitive by hand.
"""

from __future__ import annotations

import numpy as np

from policy.fact_schema import Otp
from policy.vocabulary import DecisionAction, DecisionPoint
from robot_bridge.sim.profile import otp_for_lateral
from robot_bridge.sim.world import SimWorld
from server.studies.session import StudyConfig

# The participant's cue (robot_bridge.sim.participant) that answers each decision point.
CUE_OF_POINT = {point: point.value.lower() for point in DecisionPoint}


class AssistOperator:
    """One operator at the console, watching one participant (`world`)."""

    def __init__(self, world: SimWorld, config: StudyConfig, rng: np.random.Generator):
        self.world, self.config, self.rng = world, config, rng
        self.belief = 0.0
        self.pending: tuple[DecisionPoint, Otp | None, float, float] | None = (
            None  # point, otp, shown, answer at
        )
        self.cue_since: dict[DecisionPoint, float] = {}

    def reaction(self) -> float:
        return self.config.reaction_median_s * float(self.rng.lognormal(0.0, 0.3))

    def propose(self, point: DecisionPoint, otp: Otp | None, t: float) -> None:
        """A proposal appeared on the console at `t`: it will be answered after a reaction time."""
        if self.pending is None:
            self.pending = (point, otp, t, t + self.reaction())

    def believed_otp(self, point: DecisionPoint) -> Otp:
        plan = self.world.participant.plan
        noise = 0.3 if point == DecisionPoint.START_EPISODE else 0.12
        seen = plan.lateral + float(self.rng.normal(0.0, noise))
        weight = 0.6 if point == DecisionPoint.START_EPISODE else 0.3
        otp = otp_for_lateral(weight * self.belief + (1 - weight) * seen)
        if self.rng.random() < self.config.otp_error_prob:
            otp = Otp.MIDDLE if otp is not Otp.MIDDLE else Otp.LEFT
        return otp

    def _otp_for(self, point: DecisionPoint) -> Otp | None:
        return self.believed_otp(point) if point != DecisionPoint.TRANSFER_COMPLETE else None

    def step(
        self, t: float, point: DecisionPoint | None
    ) -> tuple[DecisionAction, DecisionPoint, Otp | None, float | None] | None:
        """(action, point, otp, proposal time) when the operator acts now, else None."""
        cue = self.world.participant.visible_cue(t)
        # Like the scripted teleoperator (cue onset + reaction), a person needs a moment to notice a cue;
        # without it an approval pending when the cue begins would go through the instant it begins.
        if cue is not None and t - cue[1] < self.config.cue_perception_s:
            cue = None
        cue_point = next((p for p, c in CUE_OF_POINT.items() if cue and cue[0] == c), None)
        if self.pending is not None:
            p, proposed, shown, answer_at = self.pending
            if p != point:  # the robot moved on (e.g. a manual command): the proposal lapses
                self.pending = None
                return None
            if t < answer_at:
                return None
            self.pending = None
            if cue_point != p:
                return (DecisionAction.REJECT, p, None, shown)
            otp = self._otp_for(p)
            changed = otp is not None and proposed is not None and otp is not proposed
            action = DecisionAction.CHANGE_OTP if changed else DecisionAction.APPROVE
            return (action, p, otp if otp is not None else proposed, shown)
        if cue_point is not None and cue_point == point:
            since = self.cue_since.setdefault(cue_point, t)
            if t - since > self.config.manual_after_s + self.reaction():
                self.cue_since.pop(cue_point, None)
                return (DecisionAction.MANUAL, point, self._otp_for(point), None)
        else:
            self.cue_since.clear()
        return None

    def learned(self) -> None:
        """After a transfer the operator has seen the participant's side."""
        self.belief += 0.3 * (self.world.participant.plan.lateral - self.belief)
