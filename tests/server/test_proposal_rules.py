"""The assist workload rules of LiveSession: the confidence floor and the hysteresis after a rejection."""

from __future__ import annotations

import asyncio

import pytest

from policy.vocabulary import DecisionPoint, Primitive
from tests.server.live_fakes import AT_PARTICIPANT, AT_STORAGE, Rig, make_settings


@pytest.fixture
def make_rig(tmp_path):
    rigs = []

    def make(**overrides) -> Rig:
        rig = Rig(make_settings(tmp_path / str(len(rigs)), **overrides))
        asyncio.run(rig.live.acquire_lease("tab1"))
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()


@pytest.mark.parametrize(("floor", "proposes"), [(0.95, False), (0.85, True), (0.0, True)])
def test_the_confidence_floor_keeps_unsure_proposals_away(make_rig, floor, proposes):
    rig = make_rig(proposal_min_confidence=floor)  # the constant policy says "go" at p = 0.9
    rig.feed(6, **AT_STORAGE)
    assert (rig.live.proposal is not None) is proposes
    if proposes:
        assert rig.live.proposal.confidence == pytest.approx(0.9)
    assert rig.live.last_prediction is not None  # the prediction is still shown


def _reject(rig: Rig) -> None:
    async def scenario():
        await rig.live.reject("tab1", rig.live.proposal.id)

    asyncio.run(scenario())


def test_after_a_rejection_no_proposal_until_go_has_dropped_and_risen_again(make_rig):
    rig = make_rig(proposal_rearm_p=0.5)
    rig.feed(6, **AT_STORAGE)
    _reject(rig)
    assert rig.live.rearm_point == DecisionPoint.START_EPISODE
    rig.feed(20, **AT_STORAGE)  # still "go" at 0.9: the operator is not asked again
    assert rig.live.proposal is None and len(rig.proposals()) == 2  # pending, rejected
    rig.live.policy.go_p = 0.45  # below the re-arm level
    rig.feed(1, **AT_STORAGE)
    assert rig.live.rearm_point is None and rig.live.proposal is None
    rig.live.policy.go_p = 0.9
    rig.feed(6, **AT_STORAGE)
    assert rig.live.proposal is not None and rig.live.proposal.decision_point == DecisionPoint.START_EPISODE


def test_go_above_the_rearm_level_keeps_the_hysteresis(make_rig):
    rig = make_rig(proposal_rearm_p=0.5)
    rig.feed(6, **AT_STORAGE)
    _reject(rig)
    rig.live.policy.go_p = 0.55  # no "go" (threshold 0.6) but not below 0.5 either
    rig.feed(3, **AT_STORAGE)
    rig.live.policy.go_p = 0.9
    rig.feed(6, **AT_STORAGE)
    assert rig.live.proposal is None and rig.live.rearm_point == DecisionPoint.START_EPISODE


def test_the_hysteresis_ends_at_another_decision_point(make_rig):
    rig = make_rig(proposal_rearm_p=0.5)
    rig.feed(6, **AT_STORAGE)
    _reject(rig)
    rig.feed(6, **AT_PARTICIPANT)  # e.g. the operator drove the approach by hand
    assert rig.live.proposal is not None and rig.live.proposal.decision_point == DecisionPoint.START_TRANSFER


def test_without_the_hysteresis_the_cooldown_alone_applies(make_rig):
    rig = make_rig()  # proposal_rearm_p 0 (the default), cooldown 0 in the fakes
    rig.feed(6, **AT_STORAGE)
    _reject(rig)
    rig.feed(6, **AT_STORAGE)
    assert rig.live.rearm_point is None and rig.live.proposal is not None


def test_an_expired_proposal_starts_the_hysteresis_too(make_rig):
    rig = make_rig(proposal_rearm_p=0.5, proposal_expiry_s=0.3)
    rig.feed(6, **AT_STORAGE)
    p = rig.live.proposal
    rig.live.tick(p.expires_at + 0.01)
    assert rig.live.proposal is None and rig.live.rearm_point == DecisionPoint.START_EPISODE


def test_the_cooldown_grows_with_each_turn_down_until_the_robot_acts(make_rig):
    rig = make_rig(reject_cooldown_s=0.5, reject_cooldown_growth=2.0)
    now = [1000.0]
    rig.live.clock = rig.live.commands.clock = lambda: now[0]
    waits = []
    for _ in range(3):
        rig.feed(6, **AT_STORAGE)
        assert rig.live.proposal is not None
        _reject(rig)
        waits.append(rig.live.cooldown_until - now[0])
        rig.feed(2, **AT_STORAGE)
        assert rig.live.proposal is None  # cooling down
        now[0] += waits[-1] + 0.01
    assert waits == [0.5, 1.0, 2.0]

    async def manual():
        await rig.live.manual("tab1", Primitive.APPROACH, None)

    asyncio.run(manual())
    rig.live.running_command = None  # the approach ended (its DONE event is not what this test is about)
    rig.feed(6, **AT_STORAGE)
    _reject(rig)
    assert rig.live.cooldown_until - now[0] == 0.5
