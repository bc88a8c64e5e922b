"""The participant's hidden plan for each episode and how the robot's actions are scored.

A decision point (start episode, start transfer, transfer complete) has a hidden
`ready` time: when the participant wants the robot to act. Their visible cue
starts before it (`cue_onset`). Acting well before `ready` interrupts them
(the robot came or reached before they were ready); acting after it makes them
wait. These rules are what a closed-loop study scores a policy by.

The approach (a ~5.5 s drive from the storage desk) and the reach (~5 s to
the OTP) are judged when they reach the participant: the robot "came" when it
arrives in front of them, it "reached" when the gripper is at the OTP. The
published policy was built to anticipate by about a primitive's duration (its
labels make the 5 s before the teleoperator's action "go"), and a primitive set
off a few seconds before they are ready that arrives when they are is on time.
The retract is judged when it starts: the gripper pulls away at once. Waits are
counted from the action, as for the teleoperator: the travel itself is the
same for every condition.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from policy.fact_schema import HandoverType, Otp, Quality

# How early an action may come before the participant is ready without interrupting them, s.
EARLY_TOLERANCE_S = {"start_episode": 1.5, "start_transfer": 1.0, "transfer_complete": 0.5}
WAIT_FLAG_S = 3.0  # a single wait longer than this is noticed
BAD_TOTAL_WAIT_S = 8.0  # an episode with more waiting than this is rated BAD
DECISIONS = tuple(EARLY_TOLERANCE_S)


@dataclass
class DecisionTruth:
    """Hidden timing of one decision point and what the robot did there."""

    cue_onset: float | None = None  # the visible cue begins
    ready: float | None = None  # the participant wants the robot's action now
    prep_onset: float | None = None  # (start_episode) crafting winds down
    action: float | None = None  # when the robot's primitive started
    arrival: float | None = None  # when the action reaches them (approach: in front; reach: at the OTP)
    interrupted: bool = False
    wait_s: float = 0.0

    def score(self, decision: str, action_t: float, arrival_t: float | None = None) -> None:
        """Record the robot's action (only the first one counts).

        `arrival_t`: when the action reaches the participant (the end of the approach drive, the
        gripper at the OTP); the early check uses it, the wait is counted from the action.
        """
        if self.action is not None:
            return
        self.action = action_t
        self.arrival = action_t if arrival_t is None else max(action_t, arrival_t)
        ready = self.ready if self.ready is not None else float("inf")
        self.interrupted = self.arrival < ready - EARLY_TOLERANCE_S[decision]
        self.wait_s = max(0.0, action_t - ready) if self.ready is not None else 0.0


@dataclass
class EpisodePlan:
    """One handover episode as the participant lives it: needs, cues, preference and the robot's actions."""

    episode: int
    type: HandoverType
    lateral: float  # preferred side, -1 (participant's left = robot RIGHT) .. +1 (participant's right = robot LEFT)
    preferred: Otp
    hand: str  # "R" or "L": the hand the participant hands over with
    strength: float  # cue amplitude this episode
    start_form: str  # "look" or "raise"
    start: DecisionTruth = field(default_factory=DecisionTruth)
    transfer: DecisionTruth = field(default_factory=DecisionTruth)
    complete: DecisionTruth = field(default_factory=DecisionTruth)
    otp_at_approach: Otp | None = None
    otp_used: Otp | None = None  # the OTP of the reach
    reached_at: float | None = None  # the arm arrived at the OTP
    aborted: bool = False  # the robot left without a transfer

    def decision(self, name: str) -> DecisionTruth:
        return {
            "start_episode": self.start,
            "start_transfer": self.transfer,
            "transfer_complete": self.complete,
        }[name]

    def truth_dict(self) -> dict:
        out = asdict(self)
        for key in ("type", "preferred", "otp_at_approach", "otp_used"):
            value = getattr(self, key)
            out[key] = value.value if value is not None else None
        return out


@dataclass(frozen=True)
class EpisodeOutcome:
    """How one episode went for the participant (what a closed-loop study reports)."""

    episode: int
    type: HandoverType
    otp_used: Otp | None
    otp_preferred: Otp
    interrupted: bool
    interruptions: tuple[str, ...]  # decision points where the robot acted too early
    wait_s: float  # total time the participant waited for the robot
    waited: bool  # some single wait exceeded WAIT_FLAG_S
    wrong_side: bool
    aborted: bool
    quality: Quality
    approach_t: float | None
    transfer_start_t: float | None
    transfer_complete_t: float | None

    def as_dict(self) -> dict:
        out = asdict(self)
        for key in ("type", "otp_used", "otp_preferred", "quality"):
            value = getattr(self, key)
            out[key] = value.value if value is not None else None
        out["interruptions"] = list(self.interruptions)
        return out


def outcome_of(plan: EpisodePlan) -> EpisodeOutcome:
    truths = {name: plan.decision(name) for name in DECISIONS}
    interruptions = tuple(name for name, d in truths.items() if d.interrupted)
    wait = sum(d.wait_s for d in truths.values())
    waited = any(d.wait_s > WAIT_FLAG_S for d in truths.values())
    wrong_side = plan.otp_used is not None and plan.otp_used != plan.preferred
    bad = bool(interruptions) or wrong_side or wait > BAD_TOTAL_WAIT_S or plan.aborted
    return EpisodeOutcome(
        episode=plan.episode,
        type=plan.type,
        otp_used=plan.otp_used,
        otp_preferred=plan.preferred,
        interrupted=bool(interruptions),
        interruptions=interruptions,
        wait_s=round(wait, 3),
        waited=waited,
        wrong_side=wrong_side,
        aborted=plan.aborted,
        quality=Quality.BAD if bad else Quality.GOOD,
        approach_t=plan.start.action,
        transfer_start_t=plan.transfer.action,
        transfer_complete_t=plan.complete.action,
    )
