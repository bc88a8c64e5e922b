"""Auto mode acts only once the operator arms it; arming restarts the policy's window; what disarms it; latched
means latched for arming too. LiveSession with a fake link on a real study-record file."""

from __future__ import annotations

import asyncio
import json
import sqlite3

import pytest

from server.api_models import Mode
from server.control import ActionError
from tests.server.live_fakes import AT_STORAGE, Rig, make_settings


@pytest.fixture
def rig(tmp_path):
    rig = Rig(make_settings(tmp_path))
    yield rig
    rig.close()


def events(rig: Rig, kind: str) -> list[dict]:
    rig.recorder.flush()
    with sqlite3.connect(rig.settings.database) as conn:
        return [json.loads(d) for (d,) in conn.execute("SELECT details FROM events WHERE kind = ?", [kind])]


class Resets:
    """Wraps the rig's policy and counts `reset()` calls (the window and votes start again)."""

    def __init__(self, policy):
        self.policy, self.resets = policy, 0

    def __getattr__(self, name):
        return getattr(self.policy, name)

    def reset(self):
        self.resets += 1


def test_auto_mode_proposes_nothing_until_armed_then_acts(rig):
    rig.live.policy = Resets(rig.live.policy)

    async def scenario():
        await rig.live.set_mode("tab1", Mode.AUTO)
        rig.feed(10, **AT_STORAGE)  # the constant policy says "go" at every step
        assert rig.live.proposal is None and rig.link.sent == []
        await rig.live.arm("tab1")
        assert rig.live.policy.resets == 1 and rig.live.view().armed and rig.live.view().armed_by == "tab1"
        rig.feed(6, **AT_STORAGE)
        assert rig.live.proposal is not None and rig.live.proposal.created_at >= rig.live.armed_at

    asyncio.run(scenario())
    assert [e["by"] for e in events(rig, "armed")] == ["tab1"]


@pytest.mark.parametrize("how", ["mode", "estop", "session", "robot_lost", "operator"])
def test_what_disarms(rig, how):
    async def scenario():
        rig.arm_auto()
        rig.feed(6, **AT_STORAGE)
        assert rig.live.proposal is not None
        if how == "mode":
            await rig.live.set_mode("tab1", Mode.ASSIST)
        elif how == "estop":
            await rig.live.estop_now("tab1")
        elif how == "session":
            rig.live.bind_session(rig.live.session_id, rig.live.session_started_at)
        elif how == "robot_lost":
            rig.live.on_alive(False)
        else:
            await rig.live.disarm("tab1")

    asyncio.run(scenario())
    assert rig.live.armed_at is None and not rig.live.view().armed
    assert rig.live.proposal is None or rig.live.proposal.mode != Mode.AUTO
    reasons = {
        "mode": "mode change",
        "estop": "e-stop",
        "session": "new session",
        "robot_lost": "robot lost",
        "operator": "operator",
    }
    assert [e["reason"] for e in events(rig, "disarmed")] == [reasons[how]]


def test_arming_is_refused_outside_auto_mode_while_latched_and_without_the_lease(rig):
    async def scenario():
        with pytest.raises(ActionError) as not_auto:
            await rig.live.arm("tab1")
        await rig.live.set_mode("tab1", Mode.AUTO)
        with pytest.raises(ActionError) as not_holder:
            await rig.live.arm("tab2")
        await rig.live.estop_now("tab1")
        with pytest.raises(ActionError) as latched:
            await rig.live.arm("tab1")
        with pytest.raises(ActionError) as policy:
            await rig.live.set_policy("tab1", None, 0.3)
        with pytest.raises(ActionError) as model:
            await rig.live.set_model("tab1", object())
        return not_auto.value, not_holder.value, latched.value, policy.value, model.value

    not_auto, not_holder, latched, policy, model = asyncio.run(scenario())
    assert not_auto.status == 409 and "only auto mode" in not_auto.detail
    assert not_holder.status == 409 and "commanded by client tab1" in not_holder.detail
    for refused in (latched, policy, model):
        assert refused.status == 409 and "e-stopped" in refused.detail
    assert rig.live.armed_at is None and rig.live.mode == Mode.AUTO
