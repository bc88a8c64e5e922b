"""Online personalisation in a simulated study: the console's retrain and hot-swap path on the simulated clock.

On one of two schedules the base bundle's OTP classifier is adapted to the
participant from the session so far (`policy.personalise.personalise_bundle`,
what `handover-console personalise` and the console's retraining jobs run) and
hot-swapped into the live session (`server.hot_swap.hot_swap`, what
`PUT /api/robots/{id}/model` runs):

- every `personalise_every_min` minutes of session time (e.g. the
  questionnaire pauses between stages), once `MIN_EPISODES` episodes have finished;
- after every `personalise_after_episodes`-th finished episode, on all earlier
  episodes (what `personalise-eval --schedule online` scores offline: the
  next episode is always run by a model adapted on every episode before it).

The adaptation's settings are `StudyConfig.personalise` (default
`default_config()`). OTP labels come from the operator's corrections (assist:
every decision but a plain approval, as the console recorded it) or, in auto,
from the simulated observer, who sees which side the participant reached for
and labels a wrong side as an OTP correction.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from policy.bundle import PolicyBundle
from policy.decision_log import DecisionLog, LoggedDecision
from policy.fact_session import FactSession
from policy.vocabulary import DecisionAction, DecisionPoint
from robot_bridge.sim.world import SimWorld
from server.studies.session import StudyConfig

MIN_EPISODES = 3  # finished episodes before the first adaptation on the time schedule


def default_config():
    """The adaptation `simstudy` runs unless told otherwise: `PersonaliseConfig`'s defaults on one torch
    thread, the fine-tune capped at 10 s."""
    from policy.personalise import PersonaliseConfig

    return PersonaliseConfig(threads=1, max_seconds=10.0)


def observer_corrections(
    world: SimWorld, starts: list[tuple[float, DecisionPoint, int]]
) -> list[LoggedDecision]:
    """Auto mode: the observer labels each finished episode's side; a wrong side is an OTP correction."""
    by_episode = {o.episode: o for o in world.outcomes}
    out = []
    for t, point, episode in starts:
        outcome = by_episode.get(episode)
        if (
            outcome is not None
            and outcome.otp_used is not None
            and outcome.otp_used is not outcome.otp_preferred
        ):
            out.append(
                LoggedDecision(
                    time_s=t,
                    action=DecisionAction.CHANGE_OTP.value,
                    decision_point=point.value,
                    executed_otp=outcome.otp_preferred.value,
                )
            )
    return out


class OnlinePersonalisation:
    """When to adapt, and the adapted bundle (always from the same base, on everything seen so far).

    `every_s` > 0: every so many seconds of session time; else `after_episodes`: after every N-th finished
    episode."""

    def __init__(
        self,
        base: PolicyBundle,
        every_s: float,
        personalise_config,
        participant: str,
        after_episodes: int = 0,
    ):
        if (every_s > 0) == (after_episodes > 0):
            raise ValueError("online personalisation needs one schedule: every_s or after_episodes")
        self.base, self.every_s, self.config, self.participant = (
            base,
            every_s,
            personalise_config,
            participant,
        )
        self.after_episodes = after_episodes
        self.next_s = every_s
        self.next_episodes = after_episodes
        self.min_episodes = MIN_EPISODES if every_s > 0 else 1

    @classmethod
    def for_study(cls, base: PolicyBundle, config: StudyConfig, personalise_config, participant: str):
        """None when the study does not personalise; `personalise_config` (else `config.personalise`, else
        `default_config()`) are the adaptation's settings."""
        if not config.personalises:
            return None
        personalise_config = personalise_config or config.personalise or default_config()
        return cls(
            base,
            config.personalise_every_min * 60,
            personalise_config,
            participant,
            config.personalise_after_episodes,
        )

    def due(self, session_s: float, finished: int = 0) -> bool:
        """True once per period, or once `finished` episodes reach the next multiple of N (the next one is
        scheduled at once)."""
        if self.every_s > 0:
            if session_s + 1e-9 < self.next_s:
                return False
            self.next_s += self.every_s
            return True
        if finished < self.next_episodes:
            return False
        self.next_episodes = (finished // self.after_episodes + 1) * self.after_episodes
        return True

    def adapt(
        self,
        session: FactSession,
        world: SimWorld,
        decisions: list[LoggedDecision],
        starts: list[tuple[float, DecisionPoint, int]],
        auto: bool,
    ) -> PolicyBundle | None:
        """The personalised bundle, or None before `min_episodes` episodes have finished."""
        from policy.personalise import personalise_bundle

        finished = {o.episode for o in world.outcomes}
        if len(finished) < self.min_episodes:
            return None
        corrections = (
            observer_corrections(world, starts)
            if auto
            else [d for d in decisions if d.action != DecisionAction.APPROVE.value]
        )
        log = DecisionLog(session, corrections, participant=self.participant)
        with tempfile.TemporaryDirectory(prefix="hc-personal-") as tmp:
            # the weights are held in memory once loaded; the folder is not needed afterwards
            return personalise_bundle(
                self.base, [log], Path(tmp) / "bundle", self.participant, [max(finished) + 1], self.config
            )
