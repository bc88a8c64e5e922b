"""The exchange and crafting times calibrated to the published study (docs/SIMULATION.md, "Calibration")."""

from __future__ import annotations

import numpy as np

from policy.fact_schema import HandoverType
from policy.label_exchange import exchange_rows
from policy.labels import key_times
from robot_bridge.sim.participant import (
    EXCHANGE_MEDIAN_S,
    EXCHANGE_RANGE_S,
    EXCHANGE_SPREAD,
    ParticipantProfile,
    exchange_time,
)
from robot_bridge.sim.population import DEFAULT
from robot_bridge.sim.synth import simulate_session


def test_exchange_times_are_log_normal_around_the_type_median_times_the_participants_pace():
    rng = np.random.default_rng(0)
    for kind in HandoverType:
        for pace in (0.8, 1.3):
            draws = np.array([exchange_time(kind, pace, rng) for _ in range(4000)])
            assert draws.min() >= EXCHANGE_RANGE_S[0] and draws.max() <= EXCHANGE_RANGE_S[1]
            median = EXCHANGE_MEDIAN_S[kind] * pace
            # The median of a log-normal is its scale; 4000 draws put the sample median within 4 %.
            assert abs(np.median(draws) / median - 1.0) < 0.04
            # Quartiles at median * exp(+-0.674 sigma), inside the clip range for every type and pace.
            q25, q75 = np.quantile(draws, [0.25, 0.75])
            assert abs(np.log(q75 / q25) / (2 * 0.6745 * EXCHANGE_SPREAD) - 1.0) < 0.08


def test_participants_differ_in_pace_and_crafting_time_within_the_population_ranges():
    profiles = [ParticipantProfile.sample(np.random.default_rng(i), i) for i in range(30)]
    paces = [p.grasp_scale for p in profiles]
    work = [p.work_mean_s for p in profiles]
    assert DEFAULT.grasp_scale[0] <= min(paces) < max(paces) <= DEFAULT.grasp_scale[1]
    assert DEFAULT.work_mean_s[0] <= min(work) < max(work) <= DEFAULT.work_mean_s[1]
    assert max(paces) - min(paces) > 0.3 and max(work) - min(work) > 10.0


def test_the_hand_stays_at_the_gripper_for_the_exchange_and_the_withdrawal_is_seen_in_the_pose():
    session, truth = simulate_session(0, 10, 3)
    episodes = {e["episode"]: e for e in truth["episodes"]}
    keys = key_times(session)
    found = exchange_rows(np.asarray(session.pose), keys.transfer_start, keys.transfer_complete)
    assert len(found.tucks) >= 3 and found.fallbacks == 0
    for tuck, row in zip(found.tucks, found.exchange):
        plan = episodes[int(session.episode[tuck])]
        held = plan["complete"]["cue_onset"] - plan["reached_at"]
        assert held >= EXCHANGE_RANGE_S[0]
        # The keypoints show the withdrawal within 0.5 s of its onset in the hidden truth.
        assert 0.0 <= row * 0.1 - plan["complete"]["cue_onset"] <= 0.5
