"""A scripted Wizard-of-Oz teleoperator: watches the participant like a person would and drives the robot.

It notices a cue after a human reaction time (log-normal, median ~1.6 s),
sometimes late, and is now and then fooled by a distractor that looks like a
call for the robot. Its OTP choice comes from what it has learned about the
participant (it starts out assuming MIDDLE, as the published teleoperator did)
blended with the side the participant shows, and is occasionally wrong. Used
to synthesise FACT data and as the reference condition of closed-loop studies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policy.fact_schema import Otp
from policy.vocabulary import PRIMITIVE_FOR_DECISION
from robot_bridge.sim.fetch import Phase
from robot_bridge.sim.profile import otp_for_lateral
from robot_bridge.sim.world import SimRefusal, SimWorld

# The teleoperator's decisions ("start_episode", ...) and the primitive each starts.
_PRIMITIVE = {point.value.lower(): primitive for point, primitive in PRIMITIVE_FOR_DECISION.items()}


@dataclass(frozen=True)
class TeleoperatorStyle:
    reaction_median_s: float = 1.6
    reaction_spread: float = 0.35  # sigma of the log-normal
    late_prob: float = 0.05  # misses a cue for a few seconds
    fooled_prob: float = 0.08  # takes a look toward the storage desk for a call
    otp_error_prob: float = 0.07  # picks another OTP than it believes in
    belief_rate: float = 0.3  # how fast it learns the participant's side
    patience_s: float = 25.0  # at the participant with no cue this long: reach anyway


class ScriptedTeleoperator:
    def __init__(self, world: SimWorld, seed: int, style: TeleoperatorStyle | None = None):
        self.world = world
        self.style = style or TeleoperatorStyle()
        self._rng = np.random.default_rng([seed, 3])
        self._belief = 0.0  # learned lateral preference; 0 = MIDDLE
        self._seen: tuple[str, float] | None = None
        self._due: tuple[str, float] | None = None  # (decision, time it will act)
        self._due_otp: tuple[Otp | None] | None = None  # chosen once per due action
        self._judged_distractor: float | None = None
        self._arrived_at: float | None = None
        self.errors: list[dict] = []  # what it got wrong, for the truth sidecar

    def _reaction(self) -> float:
        style, rng = self.style, self._rng
        delay = style.reaction_median_s * float(rng.lognormal(0.0, style.reaction_spread))
        if rng.random() < style.late_prob:
            delay += float(rng.uniform(2.0, 6.0))
        return delay

    def step(self) -> None:
        """Look at the participant and the robot; act when a reaction is due."""
        world = self.world
        t = world.t
        cue = world.participant.visible_cue(t)
        if cue is not None and cue != self._seen:
            self._seen = cue
            self._due, self._due_otp = (cue[0], max(t, cue[1] + self._reaction())), None
        self._maybe_fooled(t)
        self._maybe_impatient(t)
        if self._due is not None and t >= self._due[1]:
            decision = self._due[0]
            side_seen = world.participant.plan.lateral
            if self._due_otp is None:
                self._due_otp = (self._choose_otp(decision),)
            try:
                world.start_primitive(_PRIMITIVE[decision], self._due_otp[0])
            except SimRefusal:
                return  # robot not there yet (e.g. still returning): try again next step
            self._due, self._due_otp = None, None
            if decision == "transfer_complete":  # it has seen where the participant's hand went
                self._belief += self.style.belief_rate * (side_seen - self._belief)

    def _maybe_fooled(self, t: float) -> None:
        world = self.world
        d = world.participant.active_distractor(t)
        if d is None or d.start == self._judged_distractor or self._due is not None:
            return
        self._judged_distractor = d.start
        if world.phase is Phase.AT_STORAGE and d.kind == "look_around" and d.toward_storage:
            if self._rng.random() < self.style.fooled_prob:
                self._due, self._due_otp = ("start_episode", t + self._reaction()), None
                self.errors.append({"t": round(t, 3), "kind": "fooled_by_distractor"})

    def _maybe_impatient(self, t: float) -> None:
        world = self.world
        if world.phase is not Phase.AT_PARTICIPANT:
            self._arrived_at = None
            return
        if self._arrived_at is None:
            self._arrived_at = t
        if self._due is None and t - self._arrived_at > self.style.patience_s:
            self._due, self._due_otp = ("start_transfer", t), None
            self.errors.append({"t": round(t, 3), "kind": "impatient_reach"})

    def _choose_otp(self, decision: str) -> Otp | None:
        if decision == "transfer_complete":
            return None
        rng, plan = self._rng, self.world.participant.plan
        if decision == "start_episode":  # only the lean hints at the side from the storage desk
            seen = plan.lateral + float(rng.normal(0.0, 0.3))
            estimate = 0.6 * self._belief + 0.4 * seen
        else:  # the extended hand shows it clearly
            seen = plan.lateral + float(rng.normal(0.0, 0.12))
            estimate = 0.3 * self._belief + 0.7 * seen
        otp = otp_for_lateral(estimate)
        if rng.random() < self.style.otp_error_prob:
            others = [o for o in Otp if o is not otp]
            weights = np.array([{Otp.MIDDLE: 3.0, Otp.LEFT: 1.0, Otp.RIGHT: 0.3}[o] for o in others])
            otp = others[int(rng.choice(len(others), p=weights / weights.sum()))]
            self.errors.append({"t": round(self.world.t, 3), "kind": "otp_slip", "otp": otp.value})
        return otp
