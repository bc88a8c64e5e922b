"""Label construction from a hand-built decision log (policy/retrain.py)."""

from __future__ import annotations

import numpy as np
import pytest

from policy.decision_log import DecisionLog, EpisodeLabel, LoggedDecision
from policy.fact_schema import Otp
from policy.labels import GO, OTP_STEPS, POSITIVE_STEPS, WAIT, session_samples
from policy.retrain import LabelRules, Source, build_labels, label_summary, session_labels, training_arrays
from tests.policy.fake_sessions import (
    EPISODE_ROWS,
    LEAD_IN_ROWS,
    TRANSFER_COMPLETE_OFFSET,
    TRANSFER_START_OFFSET,
    make_session,
)

OTPS = [Otp.MIDDLE, Otp.MIDDLE, Otp.LEFT]


def episode_start_row(episode: int) -> int:
    return LEAD_IN_ROWS + episode * EPISODE_ROWS


REJECT_T = 40.0  # a "go" proposal long before episode 1 starts (56.5 s): the operator said "not now"
CHANGE_ROW = episode_start_row(0) + TRANSFER_START_OFFSET  # reach: proposed MIDDLE, operator chose LEFT
MANUAL_ROW = episode_start_row(1) + TRANSFER_COMPLETE_OFFSET  # retract commanded by hand, no proposal


def _log() -> DecisionLog:
    session = make_session("p7_live", len(OTPS), otps=OTPS)
    t = session.time
    decisions = [
        LoggedDecision(
            time_s=t[episode_start_row(0)],
            action="approve",
            decision_point="START_EPISODE",
            proposed_primitive="APPROACH",
            proposed_otp="MIDDLE",
            executed_primitive="APPROACH",
            executed_otp="MIDDLE",
            proposal_id="a",
        ),
        LoggedDecision(
            time_s=t[CHANGE_ROW],
            action="change_otp",
            decision_point="START_TRANSFER",
            proposed_primitive="REACH",
            proposed_otp="MIDDLE",
            executed_primitive="REACH",
            executed_otp="LEFT",
            proposal_id="b",
        ),
        LoggedDecision(
            time_s=REJECT_T + 0.8,
            proposal_time_s=REJECT_T,
            action="reject",
            decision_point="START_EPISODE",
            proposed_primitive="APPROACH",
            proposal_id="c",
        ),
        LoggedDecision(time_s=t[MANUAL_ROW], action="manual", executed_primitive="RETRACT"),
        LoggedDecision(time_s=t[MANUAL_ROW] + 2, action="hold"),  # no decision point: ignored
    ]
    annotations = {2: EpisodeLabel(2, "BAD", ("wrong_location",)), 0: EpisodeLabel(0, "GOOD")}
    return DecisionLog(session, decisions, annotations, participant="p7")


def test_rejected_proposal_is_a_negative_at_its_time():
    log = _log()
    labels = session_labels(log, 0, "episode_start")
    rejected = labels.take(np.flatnonzero(labels.source == Source.REJECTED))
    reject_row = log.row_at(REJECT_T)
    assert rejected.samples.row.tolist() == list(range(reject_row - 4, reject_row + 1))
    assert set(rejected.samples.label.tolist()) == {WAIT}
    assert set(rejected.weight.tolist()) == {2.0}
    # Those rows appear once in the whole set (the correction replaced the executed sample).
    assert np.sum(np.isin(labels.samples.row, rejected.samples.row)) == 5


def test_otp_change_labels_the_five_seconds_before_with_the_operators_otp():
    log = _log()
    labels = session_labels(log, 0, "otp")
    changed = labels.take(np.flatnonzero(labels.source == Source.OTP_CHANGE))
    assert len(changed) == OTP_STEPS
    assert changed.samples.row.max() == CHANGE_ROW
    assert set(changed.samples.label.tolist()) == {Otp.LEFT.code}
    # The robot state said MIDDLE in those rows; no MIDDLE sample is left there.
    executed_there = labels.take(np.flatnonzero(np.isin(labels.samples.row, changed.samples.row)))
    assert set(executed_there.source.tolist()) == {Source.OTP_CHANGE}


def test_manual_primitive_without_proposal_is_a_missed_positive():
    log = _log()
    labels = session_labels(log, 0, "transfer_complete")
    missed = labels.take(np.flatnonzero(labels.source == Source.MISSED))
    assert len(missed) == POSITIVE_STEPS
    assert missed.samples.row.tolist() == list(range(MANUAL_ROW - POSITIVE_STEPS, MANUAL_ROW))
    assert set(missed.samples.label.tolist()) == {GO}
    assert set(missed.weight.tolist()) == {2.0}
    # Without the log the same rows are ordinary executed positives.
    plain = session_samples(log.session, 0, "transfer_complete")
    assert np.all(plain.label[np.isin(plain.row, missed.samples.row)] == GO)


def test_episode_rated_bad_is_dropped_by_default_and_can_be_weighted():
    log = _log()
    labels = session_labels(log, 0, "transfer_start")
    bad = labels.samples.episode == 2
    assert bad.any() and np.all(labels.weight[bad & (labels.source == Source.EXECUTED)] == 0.0)
    assert np.all(labels.weight[labels.samples.episode == 0] == 1.0)
    half = LabelRules(quality_weight={"GOOD": 1.0, "BAD": 0.5})
    weighted = session_labels(log, 0, "transfer_start", half)
    assert set(weighted.weight[weighted.samples.episode == 2].tolist()) == {0.5}


def test_veto_removes_the_executed_positive_of_the_vetoed_primitive():
    log = _log()
    start = episode_start_row(1)
    veto = LoggedDecision(
        time_s=log.session.time[start] + 0.3,
        proposal_time_s=log.session.time[start] - 0.2,
        action="veto",
        decision_point="START_EPISODE",
        proposed_primitive="APPROACH",
        proposal_id="v",
    )
    log.decisions.append(veto)
    labels = session_labels(log, 0, "episode_start")
    before = labels.take(
        np.flatnonzero((labels.samples.row < start) & (labels.samples.row >= start - POSITIVE_STEPS))
    )
    assert GO not in before.samples.label.tolist()
    assert Source.REJECTED in before.source.tolist()


def test_training_arrays_keep_every_correction_and_drop_bad_episodes():
    log = _log()
    labels = build_labels([log], "episode_start")
    x, y = training_arrays([log], labels, "episode_start", np.random.default_rng(0))
    assert x.shape[1:] == (5, 100) and len(x) == len(y)
    executed_go = int(
        np.sum((labels.source == Source.EXECUTED) & (labels.samples.label == GO) & (labels.weight > 0))
    )
    # balanced executed set (2 x positives) + 2 copies of each of the 5 rejected rows
    assert len(y) == 2 * executed_go + 10
    assert int(np.sum(y == WAIT)) == executed_go + 10


def test_summary_counts_sources_and_observer_drops():
    summary = label_summary([_log()])
    assert summary["episode_start"]["sources"]["rejected"] == 5
    assert summary["otp"]["sources"]["otp_change"] == OTP_STEPS
    assert summary["transfer_complete"]["sources"]["missed"] == POSITIVE_STEPS
    assert summary["transfer_start"]["dropped_by_observer"] > 0


def test_unknown_classifier_is_refused_by_name():
    with pytest.raises(ValueError, match="unknown classifier 'typo'"):
        session_labels(_log(), 0, "typo")
