"""The scripted teleoperator: acts on cues with a human reaction time and mostly pleases the participant."""

from __future__ import annotations

import numpy as np

from policy.fact_schema import Otp, Quality
from robot_bridge.sim.teleoperator import ScriptedTeleoperator, TeleoperatorStyle
from robot_bridge.sim.world import SimWorld
from tests.sim.helpers import profile


def _session(minutes: float, style: TeleoperatorStyle | None = None, **changes) -> SimWorld:
    w = SimWorld(profile(**changes), 1)
    teleop = ScriptedTeleoperator(w, 1, style)
    for _ in range(int(minutes * 600)):
        teleop.step()
        w.step(0.1)
    return w


def test_reacts_to_cues_after_a_human_reaction_time():
    w = _session(15, TeleoperatorStyle(late_prob=0.0, fooled_prob=0.0))
    plans = [p for p in w.participant.plans if p.complete.action is not None]
    assert len(plans) >= 4
    delays = [d.action - d.cue_onset for p in plans for d in (p.start, p.transfer, p.complete)]
    assert min(delays) > 0.3
    assert 0.8 < float(np.median(delays)) < 2.5
    assert sum(o.quality is Quality.GOOD for o in w.outcomes) >= 0.6 * len(w.outcomes)


def test_learns_a_participant_who_always_wants_robot_left():
    w = _session(20, TeleoperatorStyle(otp_error_prob=0.0), pref_start=0.9, pref_final=0.9)
    used = [o.otp_used for o in w.outcomes]
    assert len(used) >= 5
    assert all(o is Otp.LEFT for o in used)  # the offered hand shows the side clearly at the reach
    approach = [p.otp_at_approach for p in w.participant.plans if p.otp_at_approach is not None]
    assert approach[-2:] == [Otp.LEFT, Otp.LEFT]  # after a few transfers it drives there with LEFT already
