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


@pytest.mark.parametrize("turn_down", ["reject", "veto"])
def test_frames_during_the_decisions_write_bring_no_new_proposal(make_rig, turn_down):
    # The page shows how a proposal ended until the cooldown is over; a proposal made while the
    # rejection or veto is being fsynced would replace it at once and skip the cooldown.
    rig = make_rig(reject_cooldown_s=5.0)
    if turn_down == "veto":
        rig.arm_auto()
    rig.feed(6, **AT_STORAGE)
    turned_down = rig.live.proposal
    assert turned_down is not None
    write = rig.live.recorder.synced

    async def synced_while_frames_arrive(entry):
        rig.feed(6, **AT_STORAGE)  # the policy still says "go" while the decision is written
        await write(entry)

    rig.live.recorder.synced = synced_while_frames_arrive

    async def scenario():
        if turn_down == "veto":
            await rig.live.veto("tab1")
        else:
            await rig.live.reject("tab1", turned_down.id)

    asyncio.run(scenario())
    assert rig.live.proposal is None
    assert [(p.id, p.status.value) for p in rig.proposals()] == [
        (turned_down.id, "pending"),
        (turned_down.id, {"veto": "vetoed", "reject": "rejected"}[turn_down]),
    ]


def test_frames_while_a_manual_command_is_recorded_bring_no_proposal(make_rig):
    # The operator commanded the step by hand; a proposal for it made during the command's fsync would
    # ask them about something already decided.
    rig = make_rig()
    rig.live.policy.go_p = 0.45  # no "go" yet
    rig.feed(6, **AT_STORAGE)
    write = rig.live.recorder.synced

    async def synced_while_frames_arrive(entry):
        rig.live.policy.go_p = 0.9
        rig.feed(6, **AT_STORAGE)
        await write(entry)

    rig.live.recorder.synced = synced_while_frames_arrive

    async def manual():
        await rig.live.manual("tab1", Primitive.APPROACH, None)

    asyncio.run(manual())
    assert rig.live.running_command is not None and rig.live.commands.being_recorded == 0
    assert rig.live.proposal is None and rig.proposals() == []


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


@pytest.fixture(scope="module")
def floored_bundle(tmp_path_factory):
    """The default bundle's weights with a recorded floor of 0.95 at the episode start (a real bundle)."""
    from policy.bundle import default_bundle_path, load_bundle
    from policy.proposal_floor import with_proposal_floor

    floor = {"rule": "test", "classifiers": {"episode_start": {"floor": 0.95}}}
    return with_proposal_floor(load_bundle(default_bundle_path()), floor, tmp_path_factory.mktemp("b") / "b")


def test_the_constant_policy_still_proposes_at_the_default_settings(make_rig):
    rig = make_rig()  # proposal_min_confidence unset: the bundle's floor, and the constant policy has none
    assert rig.settings.proposal_min_confidence is None
    rig.feed(6, **AT_STORAGE)
    assert rig.live.proposal is not None and rig.live.proposal.confidence == pytest.approx(0.9)
    view = rig.live.policy_view()
    assert view.proposal_floor_from == "none" and set(view.proposal_floor.values()) == {0.0}


def test_a_bundles_recorded_floor_silences_a_go_under_it_and_a_setting_overrides_it(make_rig, floored_bundle):
    rig = make_rig()
    rig.live.policy.bundle = floored_bundle  # the constant policy's "go" at 0.9 under a bundle floor of 0.95
    rig.feed(6, **AT_STORAGE)
    assert rig.live.proposal is None and rig.live.last_prediction is not None
    view = rig.live.policy_view()
    assert view.proposal_floor_from == "bundle" and view.proposal_floor["episode_start"] == 0.95
    assert view.proposal_floor["transfer_start"] == 0.0  # a classifier the bundle gives no floor
    rig.feed(6, **AT_PARTICIPANT)  # START_TRANSFER: no floor recorded there, so it proposes
    assert rig.live.proposal is not None and rig.live.proposal.decision_point == DecisionPoint.START_TRANSFER

    explicit = make_rig(proposal_min_confidence=0.5)
    explicit.live.policy.bundle = floored_bundle
    explicit.feed(6, **AT_STORAGE)
    assert explicit.live.proposal is not None  # the explicit 0.5 overrides the bundle's 0.95
    assert explicit.live.policy_view().proposal_floor_from == "setting"


def test_a_hot_swap_brings_the_new_bundles_floor(tmp_path, floored_bundle):
    from policy.proposal_floor import with_proposal_floor
    from policy.runner import PolicyRunner
    from server.hot_swap import hot_swap

    other = {"rule": "test", "classifiers": {"episode_start": {"floor": 0.5}}}
    first = with_proposal_floor(floored_bundle, other, tmp_path / "first")
    rig = Rig(make_settings(tmp_path / "db"))
    try:
        rig.live.policy = PolicyRunner(first, "r1")
        assert rig.live.policy_view().proposal_floor["episode_start"] == 0.5
        hot_swap(rig.live, floored_bundle, by="tab1")
        after = rig.live.policy_view()
        assert after.model_version == floored_bundle.version and after.proposal_floor["episode_start"] == 0.95
    finally:
        rig.close()


@pytest.mark.parametrize("value", [-0.1, 1.5, "high"])
def test_a_bad_floor_is_refused_with_the_setting_named(value):
    from server.settings import SettingsError, load_settings

    with pytest.raises(SettingsError, match="proposal_min_confidence"):
        load_settings(env={}, proposal_min_confidence=value)
