"""The simulated participant: cues precede needs, the pose shows them, and the robot's timing is scored."""

from __future__ import annotations

import numpy as np
import pytest

from policy.fact_schema import Otp, Quality
from policy.keypoints import KEYPOINT_INDEX
from policy.vocabulary import Primitive
from robot_bridge.sim.fetch import Phase
from robot_bridge.sim.participant import ParticipantProfile
from robot_bridge.sim.teleoperator import ScriptedTeleoperator
from robot_bridge.sim.world import SimWorld
from tests.sim.helpers import profile, run_until, world

QUIET = {"distractor_rate_per_min": 0.01, "dropout_rate": 0.0}
NOSE, L_SH, R_SH = KEYPOINT_INDEX["nose"], KEYPOINT_INDEX["left_shoulder"], KEYPOINT_INDEX["right_shoulder"]
R_WRIST, L_WRIST = KEYPOINT_INDEX["right_wrist"], KEYPOINT_INDEX["left_wrist"]


def _teleoperated(minutes: float, seed: int = 0, **changes) -> tuple[SimWorld, list[np.ndarray], list[float]]:
    w = SimWorld(profile(**changes), seed)
    teleop = ScriptedTeleoperator(w, seed)
    poses, times = [], []
    for _ in range(int(minutes * 600)):
        teleop.step()
        poses.append(w.pose())
        times.append(w.t)
        w.step(0.1)
    return w, poses, times


def test_profiles_vary_and_stay_in_their_documented_ranges():
    profiles = [ParticipantProfile.sample(np.random.default_rng(i), i) for i in range(40)]
    assert {p.code for p in profiles} == {f"p{i + 1:02d}" for i in range(40)}
    assert all(10.0 <= p.pose_rate_hz <= 30.0 for p in profiles)
    assert all(0.0 < p.cue_strength <= 1.0 and 0.0 <= p.dropout_rate < 0.1 for p in profiles)
    assert {p.handedness for p in profiles} == {"left", "right"}
    assert len({round(p.cue_lead_s, 4) for p in profiles}) >= 38
    # Preferences start near MIDDLE and some drift toward a side.
    assert all(abs(p.preference_trend(0.0)) < 0.4 for p in profiles)
    assert sum(abs(p.preference_trend(3600.0)) > 0.4 for p in profiles) >= 10


def test_cues_precede_needs_in_every_episode():
    w, _, _ = _teleoperated(8)
    plans = [p for p in w.participant.plans if p.complete.action is not None]
    assert len(plans) >= 3
    for plan in plans:
        assert plan.start.prep_onset < plan.start.cue_onset < plan.start.ready
        assert plan.transfer.cue_onset < plan.transfer.ready
        assert plan.complete.cue_onset < plan.complete.ready


def test_participant_looks_up_before_the_episode_starts_and_extends_a_hand_before_the_transfer():
    w, poses, times = _teleoperated(8, **QUIET)
    pose = np.stack(poses)
    t = np.array(times)
    head_up = (pose[:, L_SH, 1] + pose[:, R_SH, 1]) / 2 - pose[:, NOSE, 1]  # larger = head higher
    reach_out = -np.minimum(pose[:, R_WRIST, 2], pose[:, L_WRIST, 2])  # larger = a hand nearer the camera
    crafting = np.ones(len(t), bool)
    for plan in w.participant.plans:
        if plan.complete.action is not None:
            crafting &= ~((t > plan.start.prep_onset - 2) & (t < plan.complete.action + 5))
    for plan in [p for p in w.participant.plans if p.complete.action is not None]:
        before_start = (t > plan.start.action - 1.5) & (t < plan.start.action)
        before_reach = (t > plan.transfer.action - 1.0) & (t < plan.transfer.action)
        assert head_up[before_start].mean() > head_up[crafting].mean() + 0.03
        assert reach_out[before_reach].mean() > reach_out[crafting].mean() + 0.08


@pytest.mark.parametrize("side, sign", [(0.95, -1.0), (-0.95, 1.0)])
def test_the_extended_hand_shows_the_preferred_side(side, sign):
    """Robot-LEFT (the participant's right) appears on the image's left (-x), and vice versa."""
    w = world(pref_start=side, pref_final=side, **QUIET)
    plan = w.participant.plan
    run_until(w, lambda: w.t >= plan.start.ready)
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    run_until(w, lambda: w.phase is Phase.AT_PARTICIPANT and w.t >= plan.transfer.ready)
    wrist = w.pose()[R_WRIST if plan.hand == "R" else L_WRIST]
    assert plan.preferred is (Otp.LEFT if side > 0 else Otp.RIGHT)
    assert sign * wrist[0] > 0.2


def test_pose_values_are_in_fact_ranges_with_some_dropouts():
    _, poses, _ = _teleoperated(3, dropout_rate=0.05)
    pose = np.stack(poses)
    assert pose.shape[1:] == (25, 4) and pose.dtype == np.float64
    assert np.all(np.abs(pose[:, :, :3]) <= 1.0) and np.all((pose[:, :, 3] >= 0) & (pose[:, :, 3] <= 1))
    dropped = pose[:, :, 3] == 0.0
    assert 0.005 < dropped.any(axis=1).mean() < 0.2
    assert np.all(pose[dropped][:, :3] == 0.0)  # a dropped keypoint is all zeros


def test_same_seed_same_session_other_seed_other_session():
    a = _teleoperated(1.5, seed=5)[1]
    b = _teleoperated(1.5, seed=5)[1]
    c = _teleoperated(1.5, seed=6)[1]
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


# ---------------------------------------------------------------- closed-loop scoring


def _episode(w: SimWorld, approach_at: float, retract_at, otp: Otp) -> None:
    """Drive one episode by hand: approach at an absolute time, reach when the participant is ready,
    retract at `retract_at()` (evaluated as the episode goes: the hidden ready times appear on the way)."""
    plan = w.participant.plan
    run_until(w, lambda: w.t >= approach_at)
    w.start_primitive(Primitive.APPROACH, otp)
    run_until(w, lambda: w.phase is Phase.AT_PARTICIPANT and w.t >= plan.transfer.ready)
    w.start_primitive(Primitive.REACH, otp)
    run_until(w, lambda: w.phase is Phase.EXTENDED and w.t >= retract_at())
    w.start_primitive(Primitive.RETRACT)


def test_an_episode_timed_to_the_participant_is_good():
    w = world(**QUIET)
    plan = w.participant.plan
    _episode(w, plan.start.ready, lambda: plan.complete.ready or 1e9, plan.preferred)
    (outcome,) = w.outcomes
    assert outcome.quality is Quality.GOOD and not outcome.interrupted and not outcome.wrong_side
    assert outcome.otp_used is plan.preferred


def test_coming_before_the_participant_is_ready_is_an_interruption():
    w = world(**QUIET)
    plan = w.participant.plan
    assert plan.start.cue_onset > 10.0
    _episode(w, 1.0, lambda: plan.complete.ready or 1e9, plan.preferred)
    (outcome,) = w.outcomes
    assert outcome.interrupted and "start_episode" in outcome.interruptions
    assert outcome.quality is Quality.BAD


def test_retracting_while_they_still_hold_the_object_is_an_interruption():
    w = world(**QUIET)
    plan = w.participant.plan
    _episode(w, plan.start.ready, lambda: 0.0, plan.preferred)  # retract as soon as the arm is out
    (outcome,) = w.outcomes
    assert outcome.interruptions == ("transfer_complete",)


def test_coming_late_makes_the_participant_wait():
    w = world(**QUIET)
    plan = w.participant.plan
    _episode(w, plan.start.ready + 12.0, lambda: plan.complete.ready or 1e9, plan.preferred)
    (outcome,) = w.outcomes
    assert outcome.waited and outcome.wait_s >= 12.0 and not outcome.interrupted
    assert outcome.quality is Quality.BAD


def test_reaching_to_the_other_side_is_a_wrong_side_transfer():
    w = world(pref_start=0.95, pref_final=0.95, **QUIET)
    plan = w.participant.plan
    assert plan.preferred is Otp.LEFT
    _episode(w, plan.start.ready, lambda: plan.complete.ready or 1e9, Otp.RIGHT)
    (outcome,) = w.outcomes
    assert outcome.wrong_side and outcome.otp_used is Otp.RIGHT and outcome.quality is Quality.BAD
