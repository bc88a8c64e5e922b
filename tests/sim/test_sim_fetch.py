"""The kinematic Fetch: published durations, lab geometry, hold/resume/reverse, refusals, status sequence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.vocabulary import Primitive
from robot_bridge.lab import HEADING_TO_PARTICIPANT, HEADING_TO_STORAGE, OTP_GOALS, TUCKED_GRIPPER
from robot_bridge.sim.fetch import Phase
from robot_bridge.sim.world import SimRefusal
from tests.sim.helpers import run_until, world


def _at(phase: Phase):
    return lambda w: w.phase is phase


def test_primitive_durations_are_near_the_published_ones():
    w = world()
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    approach = run_until(w, lambda: w.phase is Phase.AT_PARTICIPANT)
    w.start_primitive(Primitive.REACH, Otp.LEFT)
    reach = run_until(w, lambda: w.phase is Phase.EXTENDED)
    w.start_primitive(Primitive.RETRACT)
    tuck = run_until(w, lambda: w.robot().arm_status is not ArmStatus.TUCKING)
    return_leg = run_until(w, lambda: w.phase is Phase.AT_STORAGE)
    assert approach == pytest.approx(5.5, abs=0.7)
    assert reach == pytest.approx(5.0, abs=0.5)
    assert tuck == pytest.approx(5.1, abs=0.4)
    assert return_leg == pytest.approx(27.5, abs=5.0)


def test_base_stays_in_the_lab_and_under_the_speed_limit():
    w = world()
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    xs, thetas, speeds = [], [], []
    prev = w.robot()
    for _ in range(2000):  # 100 s: a whole episode with the retract
        if w.phase is Phase.AT_PARTICIPANT:
            w.start_primitive(Primitive.REACH, Otp.MIDDLE)
        elif w.phase is Phase.EXTENDED:
            w.start_primitive(Primitive.RETRACT)
        w.step(0.05)
        r = w.robot()
        speeds.append(math.hypot(r.base_x - prev.base_x, r.base_y - prev.base_y) / 0.05)
        xs.append(r.base_x)
        thetas.append(r.base_theta)
        assert -1.0 <= r.base_linear <= 1.0 and -1.0 <= r.base_angular <= 1.0 and -1.0 <= r.arm_linear <= 1.0
        prev = r
    assert all(-2.5 < x <= 0.0 for x in xs)
    assert 1.0 <= max(xs) - min(xs) <= 2.0
    assert max(speeds) <= 1.0
    assert any(abs(t - HEADING_TO_STORAGE) < 0.01 for t in thetas)
    assert any(abs(t - HEADING_TO_PARTICIPANT) < 0.01 for t in thetas)


def test_status_sequence_of_an_episode_follows_fact():
    w = world()
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    seen: list[Status] = []
    for _ in range(2400):
        if w.phase is Phase.AT_PARTICIPANT:
            w.start_primitive(Primitive.REACH, Otp.MIDDLE)
        elif w.phase is Phase.EXTENDED:
            w.start_primitive(Primitive.RETRACT)
        status = w.robot().status
        if not seen or seen[-1] is not status:
            seen.append(status)
        if w.phase is Phase.AT_STORAGE and len(seen) > 3:
            break
        w.step(0.05)
    expected_with_exchange = [
        Status.TO_PARTICIPANT,
        Status.PARTICIPANT_HANDOVER,
        Status.ROTATE_TO_OPERATOR,
        Status.TO_OPERATOR,
        Status.OPERATOR_HANDOVER,
        Status.ROTATE_TO_PARTICIPANT,
    ]
    expected_skipped = [s for s in expected_with_exchange if s is not Status.OPERATOR_HANDOVER]
    assert seen in (expected_with_exchange, expected_skipped)


def test_arm_reaches_the_otp_goal_and_tucks_back():
    w = world()
    w.start_primitive(Primitive.APPROACH, Otp.RIGHT)
    run_until(w, lambda: w.phase is Phase.AT_PARTICIPANT)
    assert w.robot().gripper[:3] == pytest.approx(TUCKED_GRIPPER)
    w.start_primitive(Primitive.REACH, None)  # keeps the approach's OTP
    run_until(w, lambda: w.phase is Phase.EXTENDED)
    r = w.robot()
    assert r.otp is Otp.RIGHT
    assert r.gripper[:3] == pytest.approx(OTP_GOALS[Otp.RIGHT][0])
    assert r.handover_goal[:3] == pytest.approx(OTP_GOALS[Otp.RIGHT][0])


def test_hold_freezes_the_approach_and_resume_finishes_it():
    w = world()
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    run_until(w, lambda: w.robot().progress > 0.4)
    w.hold()
    held = w.robot()
    for _ in range(40):
        w.step(0.05)
    assert w.robot().base_x == held.base_x
    assert w.robot().held and w.robot().base_status is BaseStatus.STATIONARY and w.robot().base_linear == 0.0
    w.resume()
    rest = run_until(w, lambda: w.phase is Phase.AT_PARTICIPANT)
    assert rest == pytest.approx(5.5 * (1 - held.progress), abs=0.7)


def test_reverse_mid_reach_tucks_and_allows_a_new_reach():
    w = world()
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    run_until(w, lambda: w.phase is Phase.AT_PARTICIPANT)
    w.start_primitive(Primitive.REACH, Otp.LEFT)
    run_until(w, lambda: w.robot().progress > 0.5)
    w.reverse()
    w.step(0.05)
    assert w.robot().arm_status is ArmStatus.TUCKING and w.robot().arm_linear < 0
    run_until(w, lambda: w.phase is Phase.AT_PARTICIPANT, limit_s=10)
    assert w.robot().gripper[:3] == pytest.approx(TUCKED_GRIPPER)
    w.start_primitive(Primitive.REACH, Otp.MIDDLE)
    run_until(w, lambda: w.phase is Phase.EXTENDED)


def test_reverse_mid_approach_drives_back_to_storage():
    w = world()
    start_x = w.robot().base_x
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    run_until(w, lambda: w.robot().progress > 0.5)
    w.reverse()
    w.step(0.05)
    assert w.robot().base_status is BaseStatus.TO_OPERATOR and w.robot().base_linear < 0
    run_until(w, lambda: w.phase is Phase.AT_STORAGE, limit_s=10)
    assert w.robot().base_x == pytest.approx(start_x)
    assert w.robot().primitive is None


@pytest.mark.parametrize(
    "primitive, phrase",
    [
        (Primitive.REACH, "at the participant"),
        (Primitive.RETRACT, "at the participant"),
        (Primitive.STORAGE_EXCHANGE, "after a retract"),
    ],
)
def test_primitives_that_do_not_fit_the_phase_are_refused_with_a_reason(primitive, phrase):
    w = world()
    with pytest.raises(SimRefusal) as refused:
        w.start_primitive(primitive, Otp.MIDDLE)
    assert phrase in refused.value.reason


def test_storage_exchange_can_be_commanded_when_the_experimenter_is_not_automatic():
    from robot_bridge.sim.world import SimWorld
    from tests.sim.helpers import profile

    w = SimWorld(profile(), 0, auto_storage_exchange=False)
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    run_until(w, lambda: w.phase is Phase.AT_PARTICIPANT)
    w.start_primitive(Primitive.RETRACT)  # no transfer: the arm is tucked, so no tuck either
    run_until(w, lambda: w.phase is Phase.AT_STORAGE_DESK)
    with pytest.raises(SimRefusal):
        w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    w.start_primitive(Primitive.STORAGE_EXCHANGE)
    run_until(w, lambda: w.phase is Phase.AT_STORAGE)
    assert w.robot().base_theta == pytest.approx(HEADING_TO_PARTICIPANT)


def test_a_second_primitive_while_one_runs_is_refused():
    w = world()
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    w.step(1.0)
    with pytest.raises(SimRefusal, match="still running"):
        w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    with pytest.raises(SimRefusal, match="nothing to resume"):
        world().resume()


def test_estop_halts_and_latches_until_reset():
    w = world()
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    w.step(2.0)
    w.stop()
    x = w.robot().base_x
    w.step(2.0)
    assert w.robot().base_x == x and w.robot().base_linear == 0.0
    with pytest.raises(SimRefusal, match="e-stop"):
        w.resume()
    w.reset()
    w.step(1.0)
    assert w.robot().base_x == x  # reset alone does not move the robot
    w.resume()
    run_until(w, lambda: w.phase is Phase.AT_PARTICIPANT, limit_s=10)


def test_random_commands_never_break_the_world():
    """Whatever an operator sends, in any order, only SimRefusal comes back and the robot stays in the lab."""
    rng = np.random.default_rng(11)
    w = world()
    actions = [
        *(lambda p=p: w.start_primitive(p, Otp(rng.choice([o.value for o in Otp]))) for p in Primitive),
        w.hold,
        w.resume,
        w.reverse,
        w.stop,
        w.reset,
    ]
    refused, xs = 0, []
    for _ in range(3000):
        if rng.random() < 0.15:
            try:
                actions[int(rng.integers(len(actions)))]()
            except SimRefusal:
                refused += 1
        w.step(float(rng.choice([0.02, 0.1, 0.5])))
        r = w.robot()
        assert -2.5 < r.base_x <= 0.0 and 0.0 <= r.progress <= 1.0
        assert 0.25 <= r.gripper[0] <= 0.9
        assert w.pose().shape == (25, 4)
        xs.append(r.base_x)
    assert refused > 0 and max(xs) - min(xs) > 0.5  # some commands were refused, others moved it
