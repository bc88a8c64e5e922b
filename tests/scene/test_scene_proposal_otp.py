"""The 3D view's OTP label is the console's one OTP: the open proposal's while one is pending, else the estimate.

A real LiveSession (fake link, constant policy, real study-record file: tests/server/live_fakes.py) drives a
real LabScene; the console's rule is web/js/state.js `otpView` (docs/UI.md "One OTP, one confidence").
"""

from __future__ import annotations

import asyncio

import pytest

from server.scene import LabScene
from tests.server.live_fakes import AT_STORAGE, Rig, make_settings

HIGHLIGHT = (255, 200, 40)


@pytest.fixture
def rig(tmp_path):
    rig = Rig(make_settings(tmp_path))
    # The flusher thread waits 1000 s between flushes: only the test's flush() applies updates (no race).
    rig.live.scene = LabScene(port=0, max_rate_hz=1e-3)
    yield rig
    rig.live.scene.close()
    rig.close()


def highlighted(scene: LabScene) -> list[str]:
    return [name for name, handle in scene._otp.items() if tuple(handle.color) == HIGHLIGHT]


def test_label_shows_the_pending_proposals_otp_while_the_estimate_moves_on(rig: Rig) -> None:
    scene = rig.live.scene
    rig.feed(6, **AT_STORAGE)  # the constant policy proposes an APPROACH to MIDDLE (0.8)
    proposal = rig.live.proposal
    assert proposal is not None and proposal.otp.value == "MIDDLE"
    scene.flush()
    assert scene._otp_label.text == "OTP MIDDLE 80%" and highlighted(scene) == ["MIDDLE"]

    rig.live.policy.otp = "LEFT"  # the classifier's vote moves on while the proposal waits
    rig.feed(3, **AT_STORAGE)
    assert rig.live.proposal is not None and rig.live.proposal.id == proposal.id
    assert rig.live.last_prediction.otp_probabilities["LEFT"] == pytest.approx(0.8)
    scene.flush()
    assert scene._otp_label.text == "OTP MIDDLE 80%" and highlighted(scene) == ["MIDDLE"]
    assert scene._otp_label.position == pytest.approx(scene.otp_position("MIDDLE", above=0.14))
    # The targets' sizes stay the live estimate: LEFT is now the likeliest.
    assert scene._otp["LEFT"].scale > scene._otp["MIDDLE"].scale

    asyncio.run(rig.live.reject("tab1", proposal.id))  # no proposal open: the classifier's decision again
    scene.flush()
    assert scene._otp_label.text == "OTP LEFT 80%" and highlighted(scene) == ["LEFT"]


def test_repeating_the_same_proposal_otp_sends_nothing(rig: Rig) -> None:
    scene = rig.live.scene
    scene.update_proposal_otp("RIGHT", 0.4)
    scene.flush()
    assert scene._otp_label.text == "OTP RIGHT 40%"
    for _ in range(50):
        scene.update_proposal_otp("RIGHT", 0.4)
    assert scene._pending == {}
    scene.update_proposal_otp(None)
    scene.flush()
    assert not scene._otp_label.visible  # no estimate yet and no proposal: no label
    with pytest.raises(ValueError, match="unknown proposal OTP 'UP'"):
        scene.update_proposal_otp("UP", 1.0)


def test_label_rounds_half_up_like_the_console() -> None:
    with LabScene(port=0, max_rate_hz=1e-3) as scene:
        scene.update_otp({"LEFT": 0.125, "MIDDLE": 0.5, "RIGHT": 0.375}, "RIGHT")
        scene.flush()
        assert scene._otp_label.text == "OTP RIGHT 38%"  # Math.round(37.5) = 38; Python's round() says 37
