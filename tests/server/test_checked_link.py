"""`CheckedLink`: a robot link in doubt refuses every command but ESTOP and HOLD before anything is recorded."""

from __future__ import annotations

import pytest

from policy.vocabulary import Control, Primitive
from robot_bridge.client import LinkRefused
from server.control import ActionError
from server.server_runtime import CheckedLink


class FakeClient:
    def __init__(self, problem=None, refuse_publish=False):
        self._problem, self.refuse_publish = problem, refuse_publish
        self.made, self.published = [], []

    def problem(self):
        return self._problem

    def make_command(self, action, otp=None):
        self.made.append(action)
        return action

    def publish(self, command):
        if self.refuse_publish:
            raise LinkRefused("primitive not sent: two bridges")
        self.published.append(command)


@pytest.mark.parametrize("action", [Primitive.APPROACH, Control.RESUME, Control.REVERSE, Control.RESET])
def test_a_link_in_doubt_refuses_commands_that_move_or_clear(action):
    client = FakeClient(problem="2 bridges claim robot id 'r1'")
    with pytest.raises(ActionError) as refused:
        CheckedLink("r1", client).make_command(action)
    assert refused.value.status == 409 and "2 bridges claim" in refused.value.detail
    assert client.made == []  # refused before a command (and its record) exists


@pytest.mark.parametrize("action", [Control.ESTOP, Control.HOLD])
def test_stopping_is_always_allowed(action):
    client = FakeClient(problem="state seq went backwards")
    link = CheckedLink("r1", client)
    link.publish(link.make_command(action))
    assert client.published == [action]


def test_a_doubt_that_arises_between_make_and_publish_is_a_409_too():
    link = CheckedLink("r1", FakeClient(refuse_publish=True))
    with pytest.raises(ActionError) as refused:
        link.publish(link.make_command(Primitive.REACH))
    assert refused.value.status == 409 and "two bridges" in refused.value.detail
