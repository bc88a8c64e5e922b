"""LiveSession rules with a fake link and the constant policy, on a real study-record file."""

from __future__ import annotations

import asyncio
import sqlite3
import time

import pytest

from policy.fact_schema import BaseStatus, Otp, Status
from policy.vocabulary import Control, DecisionPoint, Primitive
from server.api_models import Mode, ProposalStatus
from server.control import ActionError
from tests.server.live_fakes import AT_PARTICIPANT, AT_STORAGE, HOLDING_OUT, Rig, make_settings, state


@pytest.fixture
def rig(tmp_path):
    rig = Rig(make_settings(tmp_path))
    yield rig
    rig.close()


def rows(rig: Rig, sql: str, params=()):
    rig.recorder.flush()
    with sqlite3.connect(rig.settings.database) as conn:
        return conn.execute(sql, params).fetchall()


def test_assist_proposal_approved_with_another_otp_is_recorded_before_it_is_sent(rig):
    async def scenario():
        rig.feed(6, **AT_STORAGE)
        proposal = rig.live.proposal
        assert proposal is not None and proposal.decision_point == DecisionPoint.START_EPISODE
        assert proposal.primitive == Primitive.APPROACH and proposal.otp == Otp.MIDDLE
        assert proposal.probabilities["episode_start"][0] == pytest.approx(0.9)
        assert rig.link.sent == []  # assist: nothing moves before approval
        result = await rig.live.approve("tab1", proposal.id, Otp.LEFT)
        return proposal, result

    proposal, result = asyncio.run(scenario())
    command = rig.link.sent[0][0]
    assert (command.primitive, command.otp) == (Primitive.APPROACH, Otp.LEFT)
    assert rig.link.recorded_before_send == [True]
    decision = rows(
        rig, "SELECT action, proposed_otp, executed_primitive, executed_otp, proposal_id FROM decisions"
    )
    assert decision == [("change_otp", "MIDDLE", "APPROACH", "LEFT", proposal.id)]
    assert rows(rig, "SELECT status FROM proposals") == [("approved",)]
    assert rows(rig, "SELECT decision_id IS NOT NULL, name, otp FROM commands") == [(1, "APPROACH", "LEFT")]
    assert result.command_id == command.command_id


def test_proposals_follow_the_decision_points(rig):
    rig.feed(6, **AT_PARTICIPANT)
    reach = rig.live.proposal
    assert reach.primitive == Primitive.REACH
    rig.feed(1, **HOLDING_OUT)  # the robot moved on: the old proposal is superseded
    assert [p.status for p in rig.proposals() if p.id == reach.id][-1] == ProposalStatus.SUPERSEDED
    assert rig.live.proposal.decision_point == DecisionPoint.TRANSFER_COMPLETE
    assert rig.live.proposal.primitive == Primitive.RETRACT and rig.live.proposal.otp is None


def test_no_proposal_while_a_primitive_runs_or_in_teleop(rig):
    rig.feed(
        6,
        primitive=Primitive.APPROACH,
        progress=0.5,
        status=Status.TO_PARTICIPANT,
        base=BaseStatus.TO_PARTICIPANT,
    )
    assert rig.live.proposal is None
    rig.live.mode = Mode.TELEOP
    rig.feed(6, **AT_STORAGE)
    assert rig.live.proposal is None
    assert any(m.type == "prediction" for m in rig.messages)  # hints are still shown


def test_stale_prediction_is_never_acted_on(rig):
    async def scenario():
        rig.feed(6, **AT_STORAGE)
        rig.live.last_prediction_at = time.time() - 0.8  # the pose stream stalled
        with pytest.raises(ActionError) as err:
            await rig.live.approve("tab1", rig.live.proposal.id)
        return err.value

    error = asyncio.run(scenario())
    assert error.status == 409 and "old" in error.detail
    assert rig.link.sent == []


def test_assist_proposals_expire_and_are_recorded(rig):
    rig.feed(6, **AT_STORAGE)
    proposal = rig.live.proposal
    rig.live.tick(proposal.expires_at + 0.01)
    assert rig.live.proposal is None
    assert rig.proposals()[-1].status == ProposalStatus.EXPIRED
    assert rows(rig, "SELECT status FROM proposals") == [("expired",)]
    assert rows(rig, "SELECT action, actor FROM decisions") == [("expire", "server")]


def test_reject_records_the_operators_no(rig):
    async def scenario():
        rig.feed(6, **AT_STORAGE)
        await rig.live.reject("tab1", rig.live.proposal.id)

    asyncio.run(scenario())
    assert rows(rig, "SELECT action, reaction_time_s >= 0 FROM decisions") == [("reject", 1)]
    assert rig.link.sent == []


def test_auto_executes_after_the_grace_period_unless_vetoed(rig):
    async def scenario():
        rig.arm_auto()
        rig.feed(6, **AT_STORAGE)
        first = rig.live.proposal
        await rig.live.veto("tab1")  # within the grace period: nothing is sent
        assert rig.link.sent == []
        rig.feed(6, **AT_STORAGE)
        second = rig.live.proposal
        assert second is not None and second.id != first.id
        deadline = time.time() + 2
        while not rig.link.sent and time.time() < deadline:
            rig.feed(1, **AT_STORAGE)
            rig.live.tick()
            await asyncio.sleep(0.02)
        return first, second

    first, second = asyncio.run(scenario())
    assert rig.link.names() == ["APPROACH"]
    actions = rows(rig, "SELECT action, actor, proposal_id FROM decisions ORDER BY id")
    assert actions == [("veto", "tab1", first.id), ("auto_execute", "policy", second.id)]


def test_veto_holds_a_running_primitive(rig):
    async def scenario():
        rig.arm_auto()
        rig.feed(6, **AT_STORAGE)
        p = rig.live.proposal
        rig.live.proposal = p.model_copy(update={"execute_at": time.time()})
        rig.live.tick()
        while not rig.link.sent:
            await asyncio.sleep(0.01)
        rig.feed(
            2,
            primitive=Primitive.APPROACH,
            progress=0.2,
            status=Status.TO_PARTICIPANT,
            base=BaseStatus.TO_PARTICIPANT,
        )
        await rig.live.veto("tab1")

    asyncio.run(scenario())
    assert rig.link.names() == ["APPROACH", "HOLD"]
    assert rows(rig, "SELECT status FROM proposals") == [("vetoed",)]


def test_estop_latches_until_the_robot_accepts_reset(rig):
    async def scenario():
        rig.feed(6, **AT_STORAGE)
        await rig.live.estop_now("other-tab")  # any operator client, no lease needed
        assert rig.live.proposal is None
        with pytest.raises(ActionError):
            await rig.live.manual("tab1", Primitive.APPROACH, Otp.MIDDLE)
        assert not rig.live.estop.robot_confirmed
        rig.link.ack()
        assert rig.live.estop.robot_confirmed
        rig.feed(6, **AT_STORAGE)
        assert rig.live.proposal is None  # no proposals while e-stopped
        await rig.live.reset_estop("tab1")
        assert rig.live.estop.latched  # until the robot accepts the reset
        rig.link.ack()
        assert not rig.live.estop.latched
        await rig.live.manual("tab1", Primitive.APPROACH, None)

    asyncio.run(scenario())
    assert rig.link.names() == ["ESTOP", "RESET", "APPROACH"]
    assert not any(latched for command, latched, _ in rig.link.sent if command.type == "primitive")
    assert rows(rig, "SELECT kind FROM events WHERE kind LIKE 'estop%' ORDER BY id") == [
        ("estop",),
        ("estop_reset",),
    ]


def test_lease_one_commander_and_explicit_take_over(rig):
    async def scenario():
        await rig.live.control("tab1", Control.HOLD)  # a free lease goes to the first commander
        with pytest.raises(ActionError) as err:
            await rig.live.control("tab2", Control.RESUME)
        assert err.value.status == 409
        await rig.live.acquire_lease("tab2", take_over=True)
        await rig.live.control("tab2", Control.RESUME)
        with pytest.raises(ActionError):
            await rig.live.control("tab1", Control.HOLD)

    asyncio.run(scenario())
    assert [holder for _, _, holder in rig.link.sent] == ["tab1", "tab2"]
    taken = rows(rig, "SELECT details FROM events WHERE kind = 'lease' AND details LIKE '%taken_from%'")
    assert taken and '"taken_from":"tab1"' in taken[0][0]


def test_manual_primitive_while_proposing_is_a_recorded_correction(rig):
    async def scenario():
        rig.feed(6, **AT_PARTICIPANT)
        proposal = rig.live.proposal
        await rig.live.manual("tab1", Primitive.RETRACT, None)
        return proposal

    proposal = asyncio.run(scenario())
    assert rows(rig, "SELECT action, proposed_primitive, executed_primitive FROM decisions") == [
        ("manual", "REACH", "RETRACT")
    ]
    assert rows(rig, "SELECT status FROM proposals WHERE id = ?", [proposal.id]) == [("superseded",)]


def test_robot_lost_refuses_commands_and_drops_the_proposal(rig):
    async def scenario():
        rig.feed(6, **AT_STORAGE)
        rig.live.on_alive(False)
        assert rig.live.proposal is None
        with pytest.raises(ActionError) as err:
            await rig.live.manual("tab1", Primitive.APPROACH, None)
        return err.value

    assert "not alive" in asyncio.run(scenario()).detail
    assert rows(rig, "SELECT kind FROM events WHERE kind = 'robot_lost'") == [("robot_lost",)]


def test_frames_and_episodes_follow_the_fact_rule(rig):
    live = rig.live
    start = live.session_started_at
    phases = [dict(**AT_STORAGE)] * 5 + [
        dict(
            status=Status.TO_PARTICIPANT,
            base=BaseStatus.TO_PARTICIPANT,
            primitive=Primitive.APPROACH,
            progress=0.5,
        )
    ] * 5
    phases += [dict(**AT_PARTICIPANT)] * 5 + [dict(**AT_STORAGE)] * 3
    phases += [
        dict(
            status=Status.TO_PARTICIPANT,
            base=BaseStatus.TO_PARTICIPANT,
            primitive=Primitive.APPROACH,
            progress=0.1,
        )
    ] * 2
    for i, kwargs in enumerate(phases):
        rig.feed(1, **kwargs)
        live.tick(start + 0.1 * i + 0.001)
    frames = rows(rig, "SELECT step, episode, base_status FROM frames ORDER BY step")
    assert [f[0] for f in frames] == list(range(len(phases)))
    assert [f[1] for f in frames] == [0] * 18 + [1] * 2  # the second TO PARTICIPANT starts episode 1
    episodes = rows(rig, "SELECT number, start_time_s, end_time_s, length_s FROM episodes ORDER BY number")
    assert (
        episodes[0][0] == 0 and episodes[0][1] == pytest.approx(0.5) and episodes[0][3] == pytest.approx(1.8)
    )
    assert episodes[1][:2] == (1, pytest.approx(1.8)) and episodes[1][2] is None


def test_a_robot_reporting_a_latched_estop_latches_the_server_too(rig):
    rig.feed(6, **AT_STORAGE)
    assert rig.live.proposal is not None
    rig.feed(1, estopped=True, **AT_STORAGE)  # e.g. after a server restart
    assert rig.live.estop.latched and rig.live.estop.robot_confirmed and rig.live.proposal is None

    async def reset():
        await rig.live.reset_estop("tab1")

    asyncio.run(reset())
    assert rig.link.names() == ["RESET"]


def test_thresholds_change_live_and_are_recorded_with_each_prediction(rig):
    async def scenario():
        view = await rig.live.set_policy("tab1", {"episode_start": [0.95, 0.05]}, 0.3)
        with pytest.raises(ActionError) as err:
            await rig.live.set_policy("tab1", {"otp": [0.5]}, None)
        return view, err.value

    view, error = asyncio.run(scenario())
    assert (
        view.thresholds["episode_start"] == [0.95, 0.05] and view.vote_window_s == 0.3 and error.status == 422
    )
    rig.feed(6, **AT_STORAGE)  # go 0.9 no longer beats 0.95: no proposal
    assert rig.live.proposal is None
    assert rows(rig, "SELECT DISTINCT thresholds FROM predictions WHERE classifier = 'episode_start'") == [
        ("[0.95,0.05]",)
    ]
    assert rows(rig, "SELECT count(*) FROM events WHERE kind = 'policy'") == [(1,)]


def test_concurrent_actions_while_a_command_is_being_written(rig):
    """A veto during the auto execution's record sends HOLD at once and withholds the primitive (it is never
    sent after the HOLD); a double press sends once; a mode switch during the write withholds the command."""

    async def auto_execution_in_flight():
        rig.feed(6, **AT_STORAGE)
        p = rig.live.proposal
        task = asyncio.create_task(rig.live._execute(p, "policy", "auto_execute", p.otp))
        await asyncio.sleep(0)  # now waiting for its durable write
        return task

    async def scenario():
        rig.arm_auto()
        task = await auto_execution_in_flight()
        await rig.live.veto("tab1")
        with pytest.raises(ActionError) as vetoed:
            await task
        assert "withheld" in vetoed.value.detail and rig.link.names() == ["HOLD"]
        rig.live.running_command = None
        rig.feed(1, **AT_STORAGE)
        rig.live.mode = Mode.ASSIST
        rig.feed(6, **AT_STORAGE)
        q = rig.live.proposal
        both = await asyncio.gather(
            rig.live.approve("tab1", q.id), rig.live.approve("tab1", q.id), return_exceptions=True
        )
        assert sum(isinstance(r, ActionError) for r in both) == 1 and rig.link.names()[-1] == "APPROACH"
        rig.live.running_command = rig.live.proposal = None
        rig.arm_auto()
        task = await auto_execution_in_flight()
        await rig.live.set_mode("tab1", Mode.TELEOP)
        with pytest.raises(ActionError) as err:
            await task
        return err.value

    error = asyncio.run(scenario())
    assert "withheld" in error.detail
    assert rig.link.names() == ["HOLD", "APPROACH"]
    assert rows(rig, "SELECT count(*) FROM events WHERE kind = 'command_withheld'") == [(2,)]


def test_a_state_sent_before_the_reset_does_not_latch_again(rig):
    async def scenario():
        await rig.live.estop_now("tab1")
        rig.link.ack()
        before_reset = time.time()
        await rig.live.reset_estop("tab1")
        rig.link.ack()  # the robot handled RESET (its clock: now)
        assert not rig.live.estop.latched
        old = state(99, estopped=True, **AT_STORAGE).model_copy(update={"stamp": before_reset})
        rig.live.on_state(old)  # published before the RESET, delivered after its ack
        assert not rig.live.estop.latched

    asyncio.run(scenario())


def test_a_reset_being_recorded_when_a_new_estop_goes_out_is_never_sent_after_it(rig):
    """Order: a RESET published after a later ESTOP would clear it on the robot. It is withheld instead."""

    async def scenario():
        await rig.live.estop_now("tab1")
        rig.link.ack()
        reset = asyncio.create_task(rig.live.reset_estop("tab1"))
        await asyncio.sleep(0)  # the reset's journal entry is being fsynced
        await rig.live.estop_now("tab1")
        with pytest.raises(ActionError) as withheld:
            await reset
        return withheld.value

    withheld = asyncio.run(scenario())
    assert withheld.status == 409 and "HOLD or e-stop was sent meanwhile" in withheld.detail
    assert rig.link.names() == ["ESTOP", "ESTOP"] and rig.live.estop.latched
    assert rows(rig, "SELECT name FROM commands ORDER BY issued_at") == [("ESTOP",), ("RESET",), ("ESTOP",)]
    assert rows(rig, "SELECT count(*) FROM events WHERE kind = 'command_withheld'") == [(1,)]
