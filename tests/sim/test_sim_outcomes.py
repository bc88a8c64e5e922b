"""Scoring the robot's timing: the participant meets the robot (and its gripper) when it arrives, not when it sets off."""

from __future__ import annotations

import pytest

from policy.fact_schema import Otp
from policy.vocabulary import Primitive
from robot_bridge.sim.fetch import Phase
from robot_bridge.sim.outcomes import EARLY_TOLERANCE_S, DecisionTruth
from tests.sim.helpers import run_until, world

QUIET = {"distractor_rate_per_min": 0.01, "dropout_rate": 0.0}


def _approach_at(lead_s: float):
    """Start the approach `lead_s` before the participant is ready; returns the episode's start truth."""
    w = world(**QUIET)
    plan = w.participant.plan
    run_until(w, lambda: w.t >= plan.start.ready - lead_s)
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    run_until(w, lambda: w.phase is Phase.AT_PARTICIPANT)
    return plan.start, w.t


def test_an_approach_set_off_before_the_call_that_arrives_when_they_are_ready_is_on_time():
    start, arrived = _approach_at(4.0)  # the drive takes ~5.5 s: it arrives ~1.5 s after they are ready
    assert arrived > start.ready
    assert not start.interrupted and start.wait_s == 0.0
    assert start.arrival == pytest.approx(arrived, abs=0.3)


def test_an_approach_that_arrives_while_they_still_craft_interrupts_them():
    start, arrived = _approach_at(15.0)
    assert arrived < start.ready - EARLY_TOLERANCE_S["start_episode"]
    assert start.interrupted


def test_waits_count_from_the_action_and_other_decisions_are_judged_when_they_happen():
    late = DecisionTruth(ready=10.0)
    late.score("start_episode", 13.0, arrival_t=18.5)
    assert late.wait_s == pytest.approx(3.0) and not late.interrupted
    retract = DecisionTruth(ready=10.0)
    retract.score("transfer_complete", 9.0)  # the gripper pulls away at once
    assert retract.interrupted and retract.arrival == 9.0


def test_a_reach_is_judged_when_the_gripper_gets_to_the_offered_hand():
    w = world(**QUIET)
    plan = w.participant.plan
    run_until(w, lambda: w.t >= plan.start.ready)
    w.start_primitive(Primitive.APPROACH, Otp.MIDDLE)
    run_until(w, lambda: w.phase is Phase.AT_PARTICIPANT)
    w.start_primitive(Primitive.REACH, Otp.MIDDLE)  # at once, before they offer the hand
    reach_started = w.t
    run_until(w, lambda: w.phase is Phase.EXTENDED)
    transfer = plan.transfer
    assert transfer.action == reach_started < transfer.ready
    assert transfer.arrival == pytest.approx(w.t, abs=0.3)
    assert transfer.interrupted == (transfer.arrival < transfer.ready - EARLY_TOLERANCE_S["start_transfer"])
    early = DecisionTruth(ready=20.0)
    early.score("start_transfer", 10.0, arrival_t=15.0)  # the gripper waits there 5 s before they are ready
    assert early.interrupted
